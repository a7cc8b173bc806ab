// MVDream's MultiViewUNetModel (docs/diffusion.md, "UNet"): ResBlocks, SpatialTransformer3D blocks
// whose self-attention spans all views of a group, time + camera embedding. Built from any
// UNetConfig with the reference's key names under `model.diffusion_model.`.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <ATen/ATen.h>

#include "core/progress.h"
#include "diffusion/attention.h"
#include "diffusion/config.h"
#include "diffusion/weights.h"

namespace a3d::diffusion {

// How attention is computed. The query chunk is chosen so that one chunk's score matrix
// (batch·heads × chunk × keys floats) stays within `budget_bytes`, unless `query_chunk` > 0 fixes it.
struct AttentionOptions {
  int64_t budget_bytes = int64_t{256} << 20;
  int64_t query_chunk = 0;
};

// cos half first, then sin; freq_i = exp(−ln(max_period)·i/half) (docs/diffusion.md, "Timestep and
// camera embeddings"). [N] → [N, dim].
at::Tensor timestep_embedding(const at::Tensor& timesteps, int64_t dim, double max_period = 10000.0);

class MultiViewUNet {
 public:
  MultiViewUNet(const UNetConfig& config, Weights& weights,
                const std::string& prefix = "model.diffusion_model.");
  ~MultiViewUNet();
  MultiViewUNet(MultiViewUNet&&) noexcept;
  MultiViewUNet& operator=(MultiViewUNet&&) noexcept;

  // x [N, in, H, W] (H, W divisible by 2^(levels−1)), timesteps [N] int64, context
  // [N, T, context_dim], camera [N, camera_dim] or none, num_frames F dividing N (groups of F
  // consecutive samples share self-attention). Returns eps [N, out, H, W]. The hook, when given,
  // replaces the core of each self-attention call, or the whole attn1 call (norm1, projections,
  // core, to_out) for a SelfAttentionHook::whole_call hook (SelfAttentionSite::layer counts attn1
  // calls in order, 0…num_self_attention_layers()−1). `cancel` is polled between blocks.
  at::Tensor forward(const at::Tensor& x, const at::Tensor& timesteps, const at::Tensor& context,
                     const std::optional<at::Tensor>& camera, int64_t num_frames,
                     const SelfAttentionHook& hook = nullptr,
                     const CancellationToken* cancel = nullptr) const;

  // forward(), also returning the decoder's feature maps: features[i] is the output of
  // output_blocks[feature_blocks[i]] (after its upsample, if it has one), f32 NCHW
  // [N, C_k, H_k, W_k]. eps is the same as forward()'s. Indices must lie in
  // [0, num_output_blocks()); kInvalidArgument names a bad one. (The keypoints room's diffusion
  // features, docs/keypoints.md "Dense features", without an attention hook.)
  at::Tensor forward_features(const at::Tensor& x, const at::Tensor& timesteps, const at::Tensor& context,
                              const std::optional<at::Tensor>& camera, int64_t num_frames,
                              const std::vector<int>& feature_blocks, std::vector<at::Tensor>& features,
                              const SelfAttentionHook& hook = nullptr,
                              const CancellationToken* cancel = nullptr) const;
  int num_output_blocks() const;

  // The decoder feature maps alone (as forward_features returns them): the pass stops after the
  // last requested block, so the later decoder blocks and out_conv do not run.
  std::vector<at::Tensor> decoder_features(const at::Tensor& x, const at::Tensor& timesteps, const at::Tensor& context,
                                           const std::optional<at::Tensor>& camera, int64_t num_frames,
                                           const std::vector<int>& feature_blocks,
                                           const CancellationToken* cancel = nullptr) const;

  // time_embed(timestep_embedding(t)) (+ camera_embed(camera)): [N, time_embed_dim].
  at::Tensor embedding(const at::Tensor& timesteps, const std::optional<at::Tensor>& camera) const;

  const UNetConfig& config() const;
  int num_self_attention_layers() const;
  void set_attention_options(const AttentionOptions& options);
  const AttentionOptions& attention_options() const;

 private:
  // The pass behind forward, forward_features and decoder_features; with stop_after_features it
  // returns an undefined eps once the last feature block has run.
  at::Tensor run(const at::Tensor& x, const at::Tensor& timesteps, const at::Tensor& context,
                 const std::optional<at::Tensor>& camera, int64_t num_frames, const std::vector<int>& feature_blocks,
                 std::vector<at::Tensor>& features, const SelfAttentionHook& hook, const CancellationToken* cancel,
                 bool stop_after_features) const;

  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The query chunk for `rows` = batch·heads score rows over `keys` keys within `budget_bytes`.
int64_t choose_query_chunk(int64_t rows, int64_t queries, int64_t keys, int64_t budget_bytes);

}  // namespace a3d::diffusion
