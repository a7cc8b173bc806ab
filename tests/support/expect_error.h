// The check every room's bad-input tests make: the call throws a3d::Error with the expected code,
// and its message names the problem.
#pragma once

#include <string>
#include <utility>

#include <gtest/gtest.h>

#include "core/error.h"

namespace a3d::test {

// Runs `call`; fails unless it throws an Error with `code` whose message contains `fragment` (an
// empty fragment accepts any message).
template <typename Call>
void expect_error(ErrorCode code, const std::string& fragment, Call&& call) {
  try {
    std::forward<Call>(call)();
    ADD_FAILURE() << "no error; expected one mentioning '" << fragment << "'";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), code) << e.what();
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

template <typename Call>
void expect_invalid_argument(const std::string& fragment, Call&& call) {
  expect_error(ErrorCode::kInvalidArgument, fragment, std::forward<Call>(call));
}

}  // namespace a3d::test
