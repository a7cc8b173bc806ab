#include "diffusion/layers.h"

#include <vector>

#include "diffusion/group_norm.h"

namespace a3d::diffusion {

Linear Linear::take(Weights& w, const std::string& prefix, int64_t in, int64_t out, bool bias) {
  Linear l;
  l.weight = w.take(prefix + "weight", {out, in});
  if (bias) l.bias = w.take(prefix + "bias", {out});
  return l;
}

namespace {

// Below this many rows oneDNN's convolution set-up (a weight reorder per call) outweighs its faster
// kernel, and ATen would not pick oneDNN for so small a 1×1 convolution anyway.
constexpr int64_t kMinRowsForOneDnn = 256;

}  // namespace

at::Tensor rows_as_image(const at::Tensor& rows) {
  const at::Tensor r = rows.contiguous();
  return r.view({1, 1, r.size(0), r.size(1)}).permute({0, 3, 1, 2});
}

at::Tensor image_as_rows(const at::Tensor& image) {
  return image.permute({0, 2, 3, 1}).reshape({image.size(3), image.size(1)});
}

at::Tensor Linear::operator()(const at::Tensor& x) const {
  // f32 only: ATen sends f32 linears to the BLAS, and Debian's OpenBLAS runs at about half of what
  // oneDNN reaches on this CPU (199 vs 407 GFLOP/s for 8192×320→1280, benchmarks/diffusion/REPORT.md).
  // The same product as a 1×1 convolution over a channels-last view goes to oneDNN, with no copies:
  // rows [m, in] row-major are the NHWC image [1, in, 1, m], and the output comes back as [m, out].
  if (x.scalar_type() != at::kFloat || x.dim() < 2 || x.numel() / x.size(-1) < kMinRowsForOneDnn)
    return at::linear(x, weight, bias);
  const int64_t in = x.size(-1), out = weight.size(0), rows = x.numel() / in;
  const at::Tensor y = image_as_rows(at::conv2d(rows_as_image(x.reshape({rows, in})), weight.view({out, in, 1, 1}), bias));
  std::vector<int64_t> sizes = x.sizes().vec();
  sizes.back() = out;
  return y.view(sizes);
}

Conv2d Conv2d::take(Weights& w, const std::string& prefix, int64_t in, int64_t out, int64_t kernel,
                    int64_t stride, int64_t padding) {
  Conv2d c;
  c.weight = w.take_channels_last(prefix + "weight", {out, in, kernel, kernel});
  c.bias = w.take(prefix + "bias", {out});
  c.stride = stride;
  c.padding = padding;
  return c;
}

at::Tensor Conv2d::operator()(const at::Tensor& x) const {
  return at::conv2d(x, weight, bias, {stride, stride}, {padding, padding});
}

GroupNorm GroupNorm::take(Weights& w, const std::string& prefix, int64_t channels, double eps) {
  GroupNorm g;
  g.weight = w.take(prefix + "weight", {channels});
  g.bias = w.take(prefix + "bias", {channels});
  g.eps = eps;
  return g;
}

at::Tensor GroupNorm::operator()(const at::Tensor& x) const {
  if (x.scalar_type() == at::kBFloat16) return group_norm_bf16(x, 32, weight, bias, eps);
  return at::group_norm(x, 32, weight, bias, eps);
}

at::Tensor GroupNorm::silu(const at::Tensor& x) const {
  if (x.scalar_type() == at::kBFloat16) return group_norm_bf16(x, 32, weight, bias, eps, true);
  at::Tensor y = at::group_norm(x, 32, weight, bias, eps);
  return at::silu_(y);
}

LayerNorm LayerNorm::take(Weights& w, const std::string& prefix, int64_t channels, double eps) {
  LayerNorm l;
  l.weight = w.take(prefix + "weight", {channels});
  l.bias = w.take(prefix + "bias", {channels});
  l.eps = eps;
  return l;
}

at::Tensor LayerNorm::operator()(const at::Tensor& x) const {
  return at::layer_norm(x, {weight.size(0)}, weight, bias, eps);
}

}  // namespace a3d::diffusion
