#include "render/shaders.h"

#include "skin_vert.h"
#include "visibility_frag.h"
#include "visibility_vert.h"

namespace a3d::render::spirv {

std::span<const uint32_t> skin_vert() { return kSpirv_skin_vert; }
std::span<const uint32_t> visibility_vert() { return kSpirv_visibility_vert; }
std::span<const uint32_t> visibility_frag() { return kSpirv_visibility_frag; }

}  // namespace a3d::render::spirv
