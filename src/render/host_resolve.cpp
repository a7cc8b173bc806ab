#include "render/host_resolve.h"

#include <algorithm>
#include <array>
#include <cmath>

#include "render/image_pool.h"
#include "render/ray_hit.h"

namespace a3d::render {
namespace {

struct ColourTables {
  std::array<float, 256> to_linear{};
  std::array<uint8_t, 4097> to_srgb8{};  // linear value × 4096 → sRGB byte
  ColourTables() {
    for (int i = 0; i < 256; ++i) {
      const double c = i / 255.0;
      to_linear[i] = static_cast<float>(c <= 0.04045 ? c / 12.92 : std::pow((c + 0.055) / 1.055, 2.4));
    }
    for (int i = 0; i <= 4096; ++i) {
      const double c = i / 4096.0;
      const double s = c <= 0.0031308 ? 12.92 * c : 1.055 * std::pow(c, 1.0 / 2.4) - 0.055;
      to_srgb8[i] = static_cast<uint8_t>(std::clamp(s, 0.0, 1.0) * 255.0 + 0.5);
    }
  }
};

const ColourTables& tables() {
  static const ColourTables t;
  return t;
}

uint8_t unorm8(float c) { return static_cast<uint8_t>(std::clamp(c, 0.0f, 1.0f) * 255.0f + 0.5f); }

Eigen::Vector4f unpack_unorm(uint32_t c) {
  return {(c & 255) / 255.0f, ((c >> 8) & 255) / 255.0f, ((c >> 16) & 255) / 255.0f, (c >> 24) / 255.0f};
}

Eigen::Vector4f texel(const ResolveMesh& m, const gpu::MaterialData& mat, int x, int y) {
  x %= mat.width;
  y %= mat.height;
  if (x < 0) x += mat.width;
  if (y < 0) y += mat.height;
  const uint32_t c = m.texels[mat.texture + y * mat.width + x];
  const auto& lin = tables().to_linear;
  return {lin[c & 255], lin[(c >> 8) & 255], lin[(c >> 16) & 255], (c >> 24) / 255.0f};
}

// Bilinear, repeat wrap; glTF uv (0, 0) is the top-left corner of the image's first row.
Eigen::Vector4f sample(const ResolveMesh& m, const gpu::MaterialData& mat, float u, float v) {
  const float px = u * mat.width - 0.5f, py = v * mat.height - 0.5f;
  if (!std::isfinite(px) || !std::isfinite(py)) return Eigen::Vector4f::Ones();
  const float fx = std::floor(px), fy = std::floor(py);
  const float tx = px - fx, ty = py - fy;
  // Wrap first so that huge uvs stay in int range.
  const int x = static_cast<int>(std::fmod(fx, static_cast<float>(mat.width)));
  const int y = static_cast<int>(std::fmod(fy, static_cast<float>(mat.height)));
  const Eigen::Vector4f top = (1 - tx) * texel(m, mat, x, y) + tx * texel(m, mat, x + 1, y);
  const Eigen::Vector4f bottom = (1 - tx) * texel(m, mat, x, y + 1) + tx * texel(m, mat, x + 1, y + 1);
  return (1 - ty) * top + ty * bottom;
}

}  // namespace

void resolve_view(const ResolveMesh& m, const ResolveView& v, const RenderOptions& opt, ViewImages& out) {
  const int W = v.width, H = v.height;
  const bool want_color = opt.buffers & kColor, want_depth = opt.buffers & kDepth, want_surface = opt.buffers & kSurface;
  const cv::Vec4b bg(unorm8(opt.background[0]), unorm8(opt.background[1]), unorm8(opt.background[2]),
                     unorm8(opt.background[3]));
  auto create = [](cv::Mat& m, int rows, int cols, int type) {
    m.allocator = image_pool();
    m.create(rows, cols, type);
  };
  create(out.mask, H, W, CV_8UC1);
  if (want_color) create(out.color, H, W, CV_8UC4);
  if (want_depth) create(out.depth, H, W, CV_32FC1);
  if (want_surface) {
    create(out.triangle, H, W, CV_32SC1);
    create(out.barycentric, H, W, CV_32FC2);
  }
  // Background everywhere first (vectorised fills), then only foreground pixels are visited.
  out.mask.setTo(0);
  if (want_color) out.color.setTo(cv::Scalar(bg[0], bg[1], bg[2], bg[3]));
  if (want_depth) out.depth.setTo(0);
  if (want_surface) {
    out.triangle.setTo(-1);
    out.barycentric.setTo(cv::Scalar(0, 0));
  }
  const Eigen::Matrix3f R = v.camera_from_world.topLeftCorner<3, 3>();
  const Eigen::Vector3f T = v.camera_from_world.topRightCorner<3, 1>();
  const float ambient = std::clamp(opt.ambient, 0.0f, 1.0f);
  const auto& srgb8 = tables().to_srgb8;
  auto encode = [&](float c) { return srgb8[static_cast<int>(std::clamp(c, 0.0f, 1.0f) * 4096.0f + 0.5f)]; };
  auto normal = [&](uint32_t i) { return Eigen::Map<const Eigen::Vector3f>(m.skinned + 8 * size_t{i} + 4); };

  // Where the ray through the pixel centre meets triangle t (see ray_hit.h).
  struct Hit {
    uint32_t t, i0, i1, i2;
    RayHit hit;
  };
  auto intersect = [&](uint32_t t, const Eigen::Vector3f& d) {
    Hit h{t, m.indices[3 * size_t{t}], m.indices[3 * size_t{t} + 1], m.indices[3 * size_t{t} + 2], {}};
    h.hit = ray_hit(camera_point(R, T, m.skinned, h.i0), camera_point(R, T, m.skinned, h.i1),
                    camera_point(R, T, m.skinned, h.i2), d);
    return h;
  };

  for (int y = 0; y < H; ++y) {
    const uint32_t* ids = v.ids + static_cast<size_t>(y) * W;
    const uint32_t* small = v.small_ids ? v.small_ids + static_cast<size_t>(y) * W : nullptr;
    uint8_t* mask = out.mask.ptr<uint8_t>(y);
    cv::Vec4b* color = want_color ? out.color.ptr<cv::Vec4b>(y) : nullptr;
    float* depth = want_depth ? out.depth.ptr<float>(y) : nullptr;
    int32_t* tri = want_surface ? out.triangle.ptr<int32_t>(y) : nullptr;
    cv::Vec2f* bary = want_surface ? out.barycentric.ptr<cv::Vec2f>(y) : nullptr;
    for (int x = 0; x < W; ++x) {
      const uint32_t id = ids[x];
      const bool drawn = id != 0 && id <= v.drawn;
      const uint32_t small_id = small ? small[x] : 0;
      if (!drawn && small_id == 0) continue;
      mask[x] = 255;
      if (!color && !depth && !tri) continue;
      const Eigen::Vector3f d = pixel_ray(x, y, W, H, v.tan_half_x, v.tan_half_y);
      Hit h = intersect(drawn ? v.triangle_of[id - 1] : small_id - 1, d);
      if (drawn && small_id) {
        const Hit s = intersect(small_id - 1, d);
        if (nearer_hit(s.hit, s.t, h.hit, h.t)) h = s;
      }
      const uint32_t t = h.t, i0 = h.i0, i1 = h.i1, i2 = h.i2;
      const float b1 = h.hit.b1, b2 = h.hit.b2, b0 = 1.0f - b1 - b2;
      const Eigen::Vector3f& pc = h.hit.point;
      if (depth) depth[x] = -pc.z();
      if (tri) {
        tri[x] = static_cast<int32_t>(t);
        bary[x] = {b1, b2};
      }
      if (!color) continue;
      const gpu::MaterialData& mat = m.materials[m.tri_material[t]];
      Eigen::Vector4f albedo(mat.factor[0], mat.factor[1], mat.factor[2], mat.factor[3]);
      const gpu::Shading &s0 = m.shading[i0], &s1 = m.shading[i1], &s2 = m.shading[i2];
      if (mat.flags & gpu::kMaterialVertexColors)
        albedo = albedo.cwiseProduct(b0 * unpack_unorm(s0.color) + b1 * unpack_unorm(s1.color) +
                                     b2 * unpack_unorm(s2.color));
      if (mat.texture >= 0 && (mat.flags & gpu::kMaterialUvs)) {
        const float u = b0 * s0.uv[0] + b1 * s1.uv[0] + b2 * s2.uv[0];
        const float w = b0 * s0.uv[1] + b1 * s1.uv[1] + b2 * s2.uv[1];
        albedo = albedo.cwiseProduct(sample(m, mat, u, w));
      }
      float shade = 1.0f;
      if (opt.lighting) {
        const Eigen::Vector3f n = R * (b0 * normal(i0) + b1 * normal(i1) + b2 * normal(i2));
        const float nn = n.norm(), pn = pc.norm();
        const float ndotv = nn > 0.0f && pn > 0.0f ? std::abs(n.dot(pc)) / (nn * pn) : 1.0f;
        shade = ambient + (1.0f - ambient) * ndotv;
      }
      color[x] = {encode(albedo[0] * shade), encode(albedo[1] * shade), encode(albedo[2] * shade), 255};
    }
  }
}

}  // namespace a3d::render
