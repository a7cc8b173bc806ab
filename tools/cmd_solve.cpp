// Solve-room commands: solve (fit the skeleton to per-view correspondences, write the posed GLB)
// and make-correspondences (synthetic correspondences of a clip frame, to try the solve).
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include <fmt/format.h>

#include "args.h"
#include "asset/animation.h"
#include "asset/gltf_io.h"
#include "asset/gltf_save.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "commands.h"
#include "core/error.h"
#include "render/camera.h"
#include "solve/correspondences_io.h"
#include "solve/recovery.h"
#include "solve/solve.h"

namespace a3d::tools {
namespace {

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) invalid_argument("cannot read '{}'", path);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void write_text(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  if (!out || !(out << text)) invalid_argument("cannot write '{}'", path);
}

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string item; std::getline(ss, item, ',');)
    if (!item.empty()) out.push_back(item);
  return out;
}

solve::RobustLoss parse_loss(const std::string& s) {
  if (s == "cauchy") return solve::RobustLoss::kCauchy;
  if (s == "huber") return solve::RobustLoss::kHuber;
  if (s == "none") return solve::RobustLoss::kNone;
  invalid_argument("--loss must be cauchy, huber or none, not '{}'", s);
}

asset::Asset load_mesh(const std::string& path) {
  return path == "sample" ? asset::make_sample_asset() : asset::load_asset_file(path);
}

}  // namespace

int cmd_solve(const std::vector<std::string>& argv) {
  Args args(argv, {"per-view-root", "translation", "verbose", "fixed-prior"});
  args.allow_only({"mesh", "correspondences", "out", "result", "free-joints", "loss", "loss-scale", "prior",
                   "translation-prior", "fixed-prior", "nominal-noise",
                   "per-view-root", "root-scale", "translation", "max-iterations", "max-time", "threads", "verbose"});
  const asset::Asset a = load_mesh(args.require("mesh"));
  const solve::CorrespondenceFile file = solve::parse_correspondences(read_text(args.require("correspondences")));
  const std::string out = args.require("out");
  solve::SolveOptions o;
  o.free_joints = split(args.get("free-joints", ""));
  o.loss = parse_loss(args.get("loss", "cauchy"));
  o.loss_scale_px = args.get_double("loss-scale", o.loss_scale_px);
  o.prior_weight = args.get_double("prior", o.prior_weight);
  o.translation_prior_weight = args.get_double("translation-prior", o.translation_prior_weight);
  o.adapt_prior_to_noise = !args.has("fixed-prior");
  o.nominal_noise_px = args.get_double("nominal-noise", o.nominal_noise_px);
  o.per_view_root_rotation = args.has("per-view-root");
  o.root_rotation_scale = args.get_double("root-scale", o.root_rotation_scale);
  o.solve_translation = args.has("translation");
  o.max_iterations = args.get_int("max-iterations", o.max_iterations);
  o.max_time_s = args.get_double("max-time", o.max_time_s);
  o.threads = args.get_int("threads", o.threads);
  o.verbose_log = args.has("verbose");
  const solve::SolveInput in{&a, file.framing ? *file.framing : render::rest_framing(a), file.views, nullptr};
  const solve::SolveResult r = solve::solve_pose(in, o);
  asset::write_file(out, asset::save_posed_glb(a, r.pose));
  if (args.has("result")) write_text(args.get("result", ""), solve::result_to_json(a, r));
  fmt::print("solved {} free joints from {} correspondences: rms {:.3f} → {:.3f} px, {} iterations, {:.1f} ms ({})\n",
             r.free_joints.size(), r.after.count, r.before.rms_px, r.after.rms_px, r.iterations, 1e3 * r.time_s,
             r.termination);
  fmt::print("wrote {}\n", out);
  return 0;
}

int cmd_make_correspondences(const std::vector<std::string>& argv) {
  Args args(argv);
  args.allow_only({"mesh", "clip", "time", "views", "size", "per-view", "noise", "outliers", "seed", "out"});
  const asset::Asset a = load_mesh(args.require("mesh"));
  const std::string clip_name = args.require("clip");
  const asset::AnimationClip* clip = asset::find_clip(a, clip_name);
  if (!clip) invalid_argument("the asset has no clip '{}'", clip_name);
  const double fraction = args.get_double("time", 0.5);
  if (!(fraction >= 0 && fraction <= 1)) invalid_argument("--time {} must be a fraction of the clip in [0, 1]", fraction);
  const asset::Pose target = asset::sample_clip(a, *clip, clip->start + static_cast<float>(fraction) * clip->duration());
  solve::SyntheticOptions so;
  so.per_view = args.get_int("per-view", so.per_view);
  so.noise_px = static_cast<float>(args.get_double("noise", 0));
  so.outlier_fraction = static_cast<float>(args.get_double("outliers", 0));
  so.seed = static_cast<uint32_t>(args.get_int("seed", 1));
  const auto cams = render::reference_views(args.get_int("views", 8), args.get_int("size", 256));
  solve::CorrespondenceFile file;
  file.framing = render::rest_framing(a);
  file.views = solve::synthesize_correspondences(a, *file.framing, cams, asset::rest_pose(a.tree), target, so);
  const std::string out = args.require("out");
  write_text(out, solve::correspondences_to_json(file));
  size_t n = 0;
  for (const auto& v : file.views) n += v.correspondences.size();
  fmt::print("wrote {} ({} correspondences in {} views of '{}' at {:.2f})\n", out, n, file.views.size(), clip->name,
             fraction);
  return 0;
}

}  // namespace a3d::tools
