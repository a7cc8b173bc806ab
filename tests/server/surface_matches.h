// Exact correspondences from a rendered view's surface buffers, for the SolvePose tests and the
// server benchmark: the rest render's own pixels pinned to the surface points under them.
#pragma once

#include <cstdint>

#include "articulate3d/v1/articulate3d.pb.h"

namespace a3d::test {

// Appends one match per `stride`-th covered pixel (row-major) of `view` to `out`, at the pixel
// centre. The view must carry triangle ids and barycentrics.
inline void add_surface_matches(const articulate3d::v1::RenderedView& view, int stride,
                                articulate3d::v1::ViewCorrespondences* out) {
  const int pixels = view.triangle_id().width() * view.triangle_id().height();
  const int width = view.triangle_id().width();
  const auto* tri = reinterpret_cast<const uint32_t*>(view.triangle_id().data().data());
  const auto* bary = reinterpret_cast<const float*>(view.barycentrics().data().data());
  out->set_view(view.index());
  for (int i = 0; i < pixels; i += stride) {
    if (tri[i] == 0xFFFFFFFFu) continue;
    articulate3d::v1::Correspondence* m = out->add_matches();
    m->mutable_point()->set_triangle(tri[i]);
    m->mutable_point()->set_b1(bary[2 * i]);
    m->mutable_point()->set_b2(bary[2 * i + 1]);
    m->set_u(static_cast<float>(i % width) + 0.5f);
    m->set_v(static_cast<float>(i / width) + 0.5f);
  }
}

}  // namespace a3d::test
