// What a job's progress callback reported: the stages in order (consecutive repeats merged) and
// whether the job fraction only grew. Shared by the target-image and text-mode job tests.
#pragma once

#include <string>
#include <vector>

#include "core/progress.h"

namespace a3d::test {

struct JobProgress {
  std::vector<std::string> stages;
  double last_fraction = -1;
  bool monotonic = true;
  ProgressFn callback() {
    return [this](const ProgressEvent& e) {
      if (stages.empty() || stages.back() != e.stage) stages.push_back(e.stage);
      const double f = e.metrics.at("job_fraction");
      monotonic &= f >= last_fraction;
      last_fraction = f;
    };
  }
};

}  // namespace a3d::test
