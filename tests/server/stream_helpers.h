// Reading a job's event stream in the integration tests.
#pragma once

#include <chrono>
#include <map>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <grpcpp/grpcpp.h>

#include "articulate3d/v1/articulate3d.grpc.pb.h"

namespace a3d::test {

namespace pb = articulate3d::v1;

struct StreamOutcome {
  std::vector<articulate3d::v1::JobEvent> events;
  grpc::Status status;
  std::map<std::string, std::string> initial_metadata;  // copied: the context owns the originals
};

// Reads a whole stream; `stop_after` > 0 cancels the call after that many events.
template <typename Reader>
StreamOutcome drain_stream(grpc::ClientContext& context, Reader& reader, size_t stop_after = 0) {
  StreamOutcome out;
  articulate3d::v1::JobEvent event;
  while (reader->Read(&event)) {
    out.events.push_back(event);
    if (stop_after && out.events.size() == stop_after) {
      context.TryCancel();
      break;
    }
  }
  out.status = reader->Finish();
  for (const auto& [key, value] : context.GetServerInitialMetadata())
    out.initial_metadata[std::string(key.data(), key.size())] = std::string(value.data(), value.size());
  return out;
}

inline void expect_gap_free(const std::vector<articulate3d::v1::JobEvent>& events, int64_t first) {
  for (size_t i = 0; i < events.size(); ++i)
    ASSERT_EQ(events[i].sequence(), first + static_cast<int64_t>(i)) << "event " << i;
}

// A diagnostic job: `steps` timed steps through the real queue, store and event log.
inline pb::DiagnosticRequest diagnostic(int steps, int step_ms, const std::string& id = "",
                                        bool keep_running = false) {
  pb::DiagnosticRequest r;
  r.set_steps(steps);
  r.set_step_ms(step_ms);
  r.mutable_options()->set_job_id(id);
  r.mutable_options()->set_keep_running_on_disconnect(keep_running);
  return r;
}

inline StreamOutcome run_diagnostic(pb::Articulate3D::Stub& stub, const pb::DiagnosticRequest& request,
                                    size_t stop_after = 0, int deadline_ms = 30000) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(deadline_ms));
  auto reader = stub.RunDiagnostic(&context, request);
  return drain_stream(context, reader, stop_after);
}

inline pb::Job get_job(pb::Articulate3D::Stub& stub, const std::string& id,
                       grpc::Status* status = nullptr) {
  grpc::ClientContext context;
  pb::GetJobRequest request;
  request.set_job_id(id);
  pb::Job job;
  grpc::Status s = stub.GetJob(&context, request, &job);
  if (status) *status = s;
  return job;
}

}  // namespace a3d::test
