#version 450
// Linear-blend skinning in the vertex stage, once per pose, exactly as asset/pose.cpp
// skin_positions: K = Σ wᵢ·Mⱼᵢ over non-zero weights, p' = K·p, n' = normalise(K₃ₓ₃⁻ᵀ·n); then the
// Framing similarity. Drawn as one point per vertex with the rasteriser discarded: the bind-space
// mesh comes in through the vertex-fetch path (on lavapipe a storage-buffer load is a
// bounds-checked loop per lane; benchmarks/render/REPORT.md compares this with a compute
// shader), and the result is stored for the host cull and as the visibility pass's vertex buffer.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(location = 0) in vec4 position;  // bind space, w unused
layout(location = 1) in vec4 normal;
layout(location = 2) in uvec4 joints;   // 8 × 16-bit joint indices, two per word (low half first)
layout(location = 3) in vec4 weights0;
layout(location = 4) in vec4 weights1;

// A uniform buffer, not a storage buffer: lavapipe gathers dynamically indexed uniforms with
// unrolled loads but storage buffers with a bounds-checked loop per lane.
layout(std140, set = 0, binding = 1) uniform Joints { mat4 joint[1024]; };
layout(std430, set = 0, binding = 2) writeonly buffer Skinned { vec4 skinned[]; };  // pos, normal

layout(push_constant) uniform Push {
  vec4 framing;  // scale, offset.xyz
  uint vertex_count;
  uint influences;
} pc;

// Adds w·M for one influence. A zero weight adds exactly nothing, as the CPU path's skip does
// (matrices are validated finite), so no per-lane branch is needed.
void add(inout mat4 k, float w, uint j) { k += w * joint[j]; }

void main() {
  uint v = uint(gl_VertexIndex);
  mat4 k = mat4(0.0);
  add(k, weights0.x, joints.x & 0xffffu);
  add(k, weights0.y, joints.x >> 16u);
  add(k, weights0.z, joints.y & 0xffffu);
  add(k, weights0.w, joints.y >> 16u);
  if (pc.influences > 4u) {
    add(k, weights1.x, joints.z & 0xffffu);
    add(k, weights1.y, joints.z >> 16u);
    add(k, weights1.z, joints.w & 0xffffu);
    add(k, weights1.w, joints.w >> 16u);
  }
  mat3 linear = mat3(k);
  vec3 p = linear * position.xyz + k[3].xyz;
  vec3 n = normal.xyz;
  if (abs(determinant(linear)) > 1e-20) n = transpose(inverse(linear)) * n;
  float len = length(n);
  n = len > 0.0 ? n / len : vec3(0.0, 0.0, 1.0);
  skinned[2u * v] = vec4(pc.framing.x * p + pc.framing.yzw, 1.0);
  skinned[2u * v + 1u] = vec4(n, 0.0);
  gl_Position = vec4(0.0, 0.0, 0.0, 1.0);
}
