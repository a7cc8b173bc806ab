#include "pipeline/job.h"

#include <algorithm>

namespace a3d::pipeline::detail {

JobPlan::JobPlan(const ProgressFn& fn) : fn_(fn), start_(std::chrono::steady_clock::now()) {}

size_t JobPlan::add(std::string stage, double weight) {
  entries_.push_back({std::move(stage), std::max(0.0, weight)});
  starts_.clear();
  return entries_.size() - 1;
}

void JobPlan::rebuild() const {
  if (starts_.size() == entries_.size()) return;
  starts_.clear();
  total_ = 0;
  for (const auto& e : entries_) {
    starts_.push_back(total_);
    total_ += e.weight;
  }
}

double JobPlan::fraction(size_t index, double stage_fraction) const {
  rebuild();
  if (total_ <= 0 || index >= entries_.size()) return 0;
  const double f = (starts_[index] + entries_[index].weight * std::clamp(stage_fraction, 0.0, 1.0)) / total_;
  return std::min(1.0, f);
}

void JobPlan::report(size_t index, double stage_fraction, std::string message, ProgressEvent event) const {
  if (!fn_) return;
  const double fraction = this->fraction(index, stage_fraction);
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  event.stage = entries_.at(index).stage;
  event.message = std::move(message);
  event.metrics["job_fraction"] = fraction;
  event.metrics["job_elapsed_s"] = elapsed;
  event.metrics["job_eta_s"] = fraction > 0 ? elapsed * (1.0 - fraction) / fraction : -1.0;
  fn_(event);
}

}  // namespace a3d::pipeline::detail
