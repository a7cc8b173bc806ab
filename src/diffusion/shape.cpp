#include "diffusion/shape.h"

#include <sstream>

namespace a3d::diffusion {

std::string shape_of(const at::Tensor& t) {
  if (!t.defined()) return "undefined";
  std::ostringstream s;
  s << t.sizes();
  return s.str();
}

}  // namespace a3d::diffusion
