// Reading a job's event stream in the integration tests.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <grpcpp/grpcpp.h>

#include "articulate3d/v1/articulate3d.grpc.pb.h"

namespace a3d::test {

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

}  // namespace a3d::test
