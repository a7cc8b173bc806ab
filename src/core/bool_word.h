// How a boolean is spelt on a command line or in an environment variable, in all three programs:
// true/false, 1/0, yes/no, on/off (lower case). Flags take it as `--flag=WORD`; `--flag` alone is
// true and `--no-flag` is false.
#pragma once

#include <optional>
#include <string_view>

namespace a3d {

inline std::optional<bool> parse_bool_word(std::string_view word) {
  for (std::string_view t : {"true", "1", "yes", "on"})
    if (word == t) return true;
  for (std::string_view f : {"false", "0", "no", "off"})
    if (word == f) return false;
  return std::nullopt;
}

}  // namespace a3d
