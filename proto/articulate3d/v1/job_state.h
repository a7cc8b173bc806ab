// The lower-case word for a job state, the one spelling the server's logs, the job store's
// messages and the CLI all print (the generated JobState_Name gives the enum's constant name).
#pragma once

#include "articulate3d/v1/articulate3d.pb.h"

namespace articulate3d::v1 {

inline const char* job_state_word(JobState state) {
  switch (state) {
    case JOB_STATE_QUEUED: return "queued";
    case JOB_STATE_RUNNING: return "running";
    case JOB_STATE_SUCCEEDED: return "succeeded";
    case JOB_STATE_FAILED: return "failed";
    case JOB_STATE_CANCELLED: return "cancelled";
    case JOB_STATE_INTERRUPTED: return "interrupted";
    default: return "unspecified";
  }
}

}  // namespace articulate3d::v1
