// A tensor's shape as error messages print it: "[2, 4, 32, 32]", or "undefined".
#pragma once

#include <string>

#include <ATen/ATen.h>

namespace a3d::diffusion {

std::string shape_of(const at::Tensor& t);

}  // namespace a3d::diffusion
