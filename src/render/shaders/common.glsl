// Data layout shared by the render shaders and render/gpu_layout.h (std430). Materials and
// shading attributes are read by the host resolve only (gpu_layout.h).

struct VertexIn {
  vec4 position;  // bind space, w unused
  vec4 normal;
  uvec4 joints;   // 8 × 16-bit joint indices, two per word (low half first)
  vec4 weights0;
  vec4 weights1;
};
