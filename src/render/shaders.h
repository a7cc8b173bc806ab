// The render pipelines' SPIR-V, compiled from shaders/ at build time and embedded here, so that
// no shader file is looked up at run time.
#pragma once

#include <cstdint>
#include <span>

namespace a3d::render::spirv {

std::span<const uint32_t> skin_vert();
std::span<const uint32_t> visibility_vert();
std::span<const uint32_t> visibility_frag();

}  // namespace a3d::render::spirv
