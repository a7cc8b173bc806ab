#include "asset/accessor_reader.h"

#include <cmath>
#include <cstring>
#include <span>

#include "core/error.h"

namespace a3d::asset {
namespace {

int component_size(int component_type) {
  switch (component_type) {
    case TINYGLTF_COMPONENT_TYPE_BYTE:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return 1;
    case TINYGLTF_COMPONENT_TYPE_SHORT:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: return 2;
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT:
    case TINYGLTF_COMPONENT_TYPE_FLOAT: return 4;
    default: return 0;
  }
}

int type_components(int type) {
  switch (type) {
    case TINYGLTF_TYPE_SCALAR: return 1;
    case TINYGLTF_TYPE_VEC2: return 2;
    case TINYGLTF_TYPE_VEC3: return 3;
    case TINYGLTF_TYPE_VEC4: return 4;
    case TINYGLTF_TYPE_MAT2: return 4;
    case TINYGLTF_TYPE_MAT3: return 9;
    case TINYGLTF_TYPE_MAT4: return 16;
    default: return 0;
  }
}

// One component as double: raw, or normalised to [0, 1] / [-1, 1] as the spec defines.
double decode_component(const uint8_t* p, int component_type, bool normalized) {
  switch (component_type) {
    case TINYGLTF_COMPONENT_TYPE_FLOAT: { float f; std::memcpy(&f, p, 4); return f; }
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return normalized ? p[0] / 255.0 : p[0];
    case TINYGLTF_COMPONENT_TYPE_BYTE: {
      const auto v = static_cast<int8_t>(p[0]);
      return normalized ? std::max(v / 127.0, -1.0) : v;
    }
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
      uint16_t v; std::memcpy(&v, p, 2); return normalized ? v / 65535.0 : v;
    }
    case TINYGLTF_COMPONENT_TYPE_SHORT: {
      int16_t v; std::memcpy(&v, p, 2); return normalized ? std::max(v / 32767.0, -1.0) : v;
    }
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: { uint32_t v; std::memcpy(&v, p, 4); return v; }
    default: return 0;
  }
}

// A strided run of `count` elements inside one buffer view, range-checked.
struct ElementRun {
  const uint8_t* base = nullptr;  // nullptr: no buffer view, every element is zero
  size_t stride = 0;
};

ElementRun locate(const tinygltf::Model& model, int view_index, size_t byte_offset, size_t count,
                  size_t element_size, bool allow_stride, const std::string& what) {
  ElementRun run;
  if (view_index < 0) return run;
  const std::span<const uint8_t> view = buffer_view_bytes(model, view_index, what);
  const auto& bv = model.bufferViews[view_index];
  size_t stride = element_size;
  if (allow_stride && bv.byteStride != 0) {
    if (bv.byteStride < element_size)
      invalid_argument("{}: bufferView {} byteStride {} is smaller than one element ({} bytes)", what,
                       view_index, bv.byteStride, element_size);
    stride = bv.byteStride;
  }
  if (count > 0) {
    // 128-bit-safe in practice: every factor is below 2^40 after the checks above.
    const unsigned __int128 need =
        static_cast<unsigned __int128>(byte_offset) + static_cast<unsigned __int128>(stride) * (count - 1) +
        element_size;
    if (need > view.size())
      invalid_argument("{}: {} elements from byte {} (stride {}) need {} bytes, bufferView {} has {}", what,
                       count, byte_offset, stride, static_cast<uint64_t>(std::min<unsigned __int128>(need, UINT64_MAX)),
                       view_index, view.size());
  }
  run.base = view.data() + byte_offset;
  run.stride = stride;
  return run;
}

struct Layout {
  int components = 0;
  int component_bytes = 0;
};

Layout check_accessor(const tinygltf::Model& model, int index, std::initializer_list<int> allowed_types,
                      const std::string& what, size_t max_elements) {
  if (index < 0 || static_cast<size_t>(index) >= model.accessors.size())
    invalid_argument("{}: accessor {} does not exist (the file has {})", what, index, model.accessors.size());
  const auto& acc = model.accessors[index];
  bool type_ok = false;
  for (int t : allowed_types) type_ok |= (t == acc.type);
  if (!type_ok) invalid_argument("{}: accessor {} has an unexpected element type {}", what, index, acc.type);
  Layout layout{type_components(acc.type), component_size(acc.componentType)};
  if (layout.components == 0 || layout.component_bytes == 0)
    invalid_argument("{}: accessor {} has an invalid component type {}", what, index, acc.componentType);
  if (acc.count > max_elements)
    fail(ErrorCode::kResourceExhausted, "{}: accessor {} has {} elements, the limit is {}", what, index, acc.count,
         max_elements);
  return layout;
}

// Reads every component of accessor `index` through `store(element, component, bytes)`.
template <typename Store>
void walk_accessor(const tinygltf::Model& model, int index, const Layout& layout, const std::string& what,
                   Store&& store) {
  const auto& acc = model.accessors[index];
  const size_t element_size = size_t(layout.components) * layout.component_bytes;
  const ElementRun run = locate(model, acc.bufferView, acc.byteOffset, acc.count, element_size, true, what);
  static const uint8_t kZero[8] = {};
  for (size_t e = 0; e < acc.count; ++e)
    for (int c = 0; c < layout.components; ++c)
      store(e, c, run.base ? run.base + e * run.stride + size_t(c) * layout.component_bytes : kZero);

  if (!acc.sparse.isSparse) return;
  const auto& sp = acc.sparse;
  if (sp.count < 0 || static_cast<size_t>(sp.count) > acc.count)
    invalid_argument("{}: accessor {} sparse count {} exceeds its count {}", what, index, sp.count, acc.count);
  const int index_bytes = component_size(sp.indices.componentType);
  if (index_bytes == 0 || sp.indices.componentType == TINYGLTF_COMPONENT_TYPE_FLOAT ||
      sp.indices.componentType == TINYGLTF_COMPONENT_TYPE_BYTE ||
      sp.indices.componentType == TINYGLTF_COMPONENT_TYPE_SHORT)
    invalid_argument("{}: accessor {} sparse indices have an invalid component type", what, index);
  if (sp.indices.byteOffset < 0 || sp.values.byteOffset < 0 || sp.indices.bufferView < 0 || sp.values.bufferView < 0)
    invalid_argument("{}: accessor {} sparse storage is invalid", what, index);
  const ElementRun idx = locate(model, sp.indices.bufferView, size_t(sp.indices.byteOffset), size_t(sp.count),
                                size_t(index_bytes), false, what + " (sparse indices)");
  const ElementRun val = locate(model, sp.values.bufferView, size_t(sp.values.byteOffset), size_t(sp.count),
                                element_size, false, what + " (sparse values)");
  for (int s = 0; s < sp.count; ++s) {
    const double target = decode_component(idx.base + size_t(s) * index_bytes, sp.indices.componentType, false);
    if (target >= static_cast<double>(acc.count))
      invalid_argument("{}: accessor {} sparse index {} is out of range (count {})", what, index,
                       static_cast<uint64_t>(target), acc.count);
    for (int c = 0; c < layout.components; ++c)
      store(static_cast<size_t>(target), c, val.base + size_t(s) * element_size + size_t(c) * layout.component_bytes);
  }
}

}  // namespace

std::span<const uint8_t> buffer_view_bytes(const tinygltf::Model& model, int view_index, const std::string& what) {
  if (view_index < 0 || static_cast<size_t>(view_index) >= model.bufferViews.size())
    invalid_argument("{}: bufferView {} does not exist (the file has {})", what, view_index, model.bufferViews.size());
  const auto& bv = model.bufferViews[view_index];
  if (bv.buffer < 0 || static_cast<size_t>(bv.buffer) >= model.buffers.size())
    invalid_argument("{}: bufferView {} names buffer {}, which does not exist", what, view_index, bv.buffer);
  const auto& data = model.buffers[bv.buffer].data;
  if (bv.byteOffset > data.size() || bv.byteLength > data.size() - bv.byteOffset)
    invalid_argument("{}: bufferView {} (bytes {}..{}) lies outside buffer {} ({} bytes): truncated or corrupt",
                     what, view_index, bv.byteOffset, uint64_t(bv.byteOffset) + bv.byteLength, bv.buffer, data.size());
  return {data.data() + bv.byteOffset, bv.byteLength};
}

namespace {

// Both readers: validate the layout and the byte range before allocating (so a hostile count
// cannot make us allocate before failing), then decode every component with `decode`.
template <typename T, typename Decode>
AccessorData<T> read_accessor(const tinygltf::Model& model, int index, std::initializer_list<int> allowed_types,
                              const std::string& what, size_t max_elements, Decode decode) {
  const Layout layout = check_accessor(model, index, allowed_types, what, max_elements);
  const auto& acc = model.accessors[index];
  AccessorData<T> out;
  out.count = acc.count;
  out.components = layout.components;
  locate(model, acc.bufferView, acc.byteOffset, acc.count, size_t(layout.components) * layout.component_bytes,
         true, what);
  out.values.resize(acc.count * layout.components);
  walk_accessor(model, index, layout, what, [&](size_t e, int c, const uint8_t* p) {
    out.values[e * layout.components + c] = decode(p, acc);
  });
  return out;
}

}  // namespace

AccessorData<float> read_float_accessor(const tinygltf::Model& model, int index,
                                        std::initializer_list<int> allowed_types, const std::string& what,
                                        size_t max_elements) {
  AccessorData<float> out = read_accessor<float>(
      model, index, allowed_types, what, max_elements, [](const uint8_t* p, const tinygltf::Accessor& acc) {
        return static_cast<float>(decode_component(p, acc.componentType, acc.normalized));
      });
  for (size_t i = 0; i < out.values.size(); ++i)
    if (!std::isfinite(out.values[i]))
      invalid_argument("{}: element {} of accessor {} is NaN or infinite", what, i / out.components, index);
  return out;
}

AccessorData<uint32_t> read_uint_accessor(const tinygltf::Model& model, int index,
                                          std::initializer_list<int> allowed_types, const std::string& what,
                                          size_t max_elements) {
  if (index >= 0 && size_t(index) < model.accessors.size()) {
    const int type = model.accessors[index].componentType;
    if (type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE && type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT &&
        type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT)
      invalid_argument("{}: accessor {} must hold unsigned integers (component type {})", what, index, type);
  }
  return read_accessor<uint32_t>(model, index, allowed_types, what, max_elements,
                                 [](const uint8_t* p, const tinygltf::Accessor& acc) {
                                   return static_cast<uint32_t>(decode_component(p, acc.componentType, false));
                                 });
}

}  // namespace a3d::asset
