// The text mode of the Articulate job: the targets are generated from a prompt by RSActrl, then
// the target-image job (keypoints → annealed solve → save) poses the asset to them.
//
//   render → VAE encode → DDIM inversion (source prompt) → RSActrl articulation (target prompt)
//   → decode → keypoints (source renders vs generated targets) → solve → save
//
// Everything before the articulation depends only on the asset, the views, the image size, the
// source and negative prompts and the inversion options, so it is prepared once per asset and
// kept in an ArticulationCache (articulation_cache.h): N prompts on one asset cost one inversion
// plus N articulations.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "diffusion/rsactrl.h"
#include "pipeline/articulation_cache.h"
#include "pipeline/tail.h"

namespace a3d::diffusion {
class MvDreamModel;
}

namespace a3d::pipeline {

struct TextModeOptions {
  // What the asset is, in the prompt's words ("a fox"); empty: default_source_prompt(asset).
  std::string source_prompt;
  std::string negative_prompt;
  // Appended to the source and target prompts (not the negative one), as the reference scripts do.
  std::string prompt_suffix = ", 3d asset";
  // Steps, guidance, inversion mode, depth mode and depth, anchoring, rewiring. Depth search
  // (DepthMode::kSearch) scores one articulation per candidate depth inside rsactrl::generate, so
  // it runs uncached (the cache still supplies the renders and latents).
  diffusion::RsactrlOptions rsactrl;
};

// "a fox" from an asset named "Fox" (file or scene name, digits/underscores/"rig"/"model" words
// dropped); "an animal" when nothing usable is left.
std::string default_source_prompt(const asset::Asset& asset);

// The features method's extractor on the resident MVDream UNet (no extra network): DIFT's tap
// (self-attention layer 9, output_blocks[5]) when the UNet has it, else its last stride-2 and
// stride-1 decoder layers (small configs); input at the model's image size, a grid of a quarter
// of it, the empty prompt as context. The model must outlive the extractor.
std::shared_ptr<const keypoints::FeatureExtractor> resident_feature_extractor(const diffusion::MvDreamModel& model);

// What the text mode adds to the job's metrics.
struct TextModeMetrics {
  std::string target_prompt, source_prompt;
  bool cache_hit = false;      // renders, latents and inversion came from the cache
  bool inversion_ran = false;  // this job ran the DDIM inversion (false on a cache hit)
  int depth = 0;               // the articulation's start depth, as chosen
  diffusion::DepthMode depth_mode = diffusion::DepthMode::kFixed;
  int64_t unet_calls = 0, unet_images = 0;  // in this job
  std::vector<double> inversion_noise_difference_rms;
  ArticulationCacheStats cache;  // after the job (empty when no cache was given)
};

struct TextArticulateResult {
  // timings: "render", "encode", "source keypoints" (methods features and superanimal) and
  // "inversion" on a miss (absent on a cache hit), then
  // "articulation", "decode", "keypoints", "solve", "refine", "save". targets: the generated views
  // (RGB8).
  ArticulateResult job;
  TextModeMetrics text;
};

// Poses `asset` as `target_prompt` describes. options.image_size must equal the model's image
// size. `cache` may be null (then nothing is reused). Errors are a3d::Error naming the stage
// ("inversion: ...", "keypoints: ..."); kCancelled from `cancel` within one UNet block.
// Progress: one stream over the whole job, stage weights from the planned UNet work.
TextArticulateResult articulate_prompt(render::Renderer& renderer,
                                       const diffusion::MvDreamModel& model,
                                       const asset::Asset& asset, const std::string& target_prompt,
                                       const ArticulateOptions& options,
                                       const TextModeOptions& text_options,
                                       ArticulationCache* cache,
                                       const keypoints::KeypointModels& keypoint_models = {},
                                       const CancellationToken& cancel = {},
                                       const ProgressFn& progress = {});

struct MultiPromptResult {
  std::vector<TextArticulateResult> prompts;  // in prompt order, each with its own posed GLB
  // The asset with one clip (options.save.clip_name) holding rest at 0 and prompt i's pose at
  // (i + 1) · clip_duration / N; the nodes carry the last prompt's pose.
  std::vector<uint8_t> glb;
  std::vector<StageTiming> timings;  // summed over prompts, in first-seen stage order
};

// Several prompts on one asset: the source side is prepared once (through `cache`, or a private
// one when null) and every prompt runs articulation → solve. One progress stream for all.
MultiPromptResult articulate_prompts(render::Renderer& renderer,
                                     const diffusion::MvDreamModel& model,
                                     const asset::Asset& asset,
                                     const std::vector<std::string>& target_prompts,
                                     const ArticulateOptions& options,
                                     const TextModeOptions& text_options,
                                     ArticulationCache* cache,
                                     const keypoints::KeypointModels& keypoint_models = {},
                                     const CancellationToken& cancel = {},
                                     const ProgressFn& progress = {});

}  // namespace a3d::pipeline
