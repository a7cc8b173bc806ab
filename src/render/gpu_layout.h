// Host mirrors of the std430 structs in shaders/common.glsl and of the push-constant blocks.
#pragma once

#include <cstdint>

namespace a3d::render::gpu {

struct VertexIn {
  float position[4];
  float normal[4];
  uint32_t joints[4];  // 8 × u16, low half first
  float weights0[4];
  float weights1[4];
};
static_assert(sizeof(VertexIn) == 80);

struct MaterialData {
  float factor[4];
  int32_t texture, width, height, flags;
};
static_assert(sizeof(MaterialData) == 32);
constexpr int32_t kMaterialVertexColors = 1, kMaterialUvs = 2;

struct Shading {
  float uv[2];
  uint32_t color;
  uint32_t pad;
};
static_assert(sizeof(Shading) == 16);

struct SkinPush {
  float framing[4];  // scale, offset
  uint32_t vertex_count, influences;
};


}  // namespace a3d::render::gpu
