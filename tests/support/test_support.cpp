#include "support/test_support.h"

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <mutex>
#include <random>
#include <stdexcept>
#include <unistd.h>

namespace a3d::test {

std::string shared_dir() {
  if (const char* env = std::getenv("A3D_SHARED_DIR"); env && *env) return env;
  return A3D_SHARED_DIR_DEFAULT;
}

std::string shared_path(const std::string& relative) { return shared_dir() + "/" + relative; }
std::string source_dir() { return A3D_SOURCE_DIR; }
std::string binary_dir() { return A3D_BINARY_DIR; }

namespace {
namespace fs = std::filesystem;

// Where GLBs written by the tests are kept for the glTF validator (scripts/test sets it), or "".
std::string keep_glbs_dir() {
  const char* env = std::getenv("A3D_KEEP_GLBS_DIR");
  return env && *env ? env : "";
}

// A name no other test process picks: the test program's pid and a counter.
fs::path kept_name(const std::string& stem) {
  static std::mutex mu;
  static int counter = 0;
  std::lock_guard lock(mu);
  return fs::path(keep_glbs_dir()) / (std::to_string(::getpid()) + "-" + std::to_string(counter++) + "-" + stem);
}

struct TempDirs {
  std::mutex mu;
  std::vector<fs::path> dirs;
  ~TempDirs() {
    std::error_code ec;
    for (auto& d : dirs) {
      if (!keep_glbs_dir().empty()) {
        fs::create_directories(keep_glbs_dir(), ec);
        for (auto it = fs::recursive_directory_iterator(d, ec); !ec && it != fs::recursive_directory_iterator();
             it.increment(ec))
          if (it->is_regular_file(ec) && it->path().extension() == ".glb")
            fs::copy_file(it->path(), kept_name(it->path().filename().string()), ec);
      }
      fs::remove_all(d, ec);
    }
  }
};
TempDirs& temp_dirs() {
  static TempDirs dirs;
  return dirs;
}
}  // namespace

std::string temp_dir(const std::string& prefix) {
  std::random_device rd;
  auto base = std::filesystem::temp_directory_path();
  for (int attempt = 0; attempt < 100; ++attempt) {
    auto p = base / (prefix + "-" + std::to_string(rd()));
    if (std::filesystem::create_directory(p)) {
      std::lock_guard lock(temp_dirs().mu);
      temp_dirs().dirs.push_back(p);
      return p.string();
    }
  }
  throw std::runtime_error("could not create a temporary directory for " + prefix);
}

std::vector<unsigned char> read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open " + path);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void keep_glb(const std::vector<uint8_t>& bytes, const std::string& name) {
  if (keep_glbs_dir().empty()) return;
  std::error_code ec;
  fs::create_directories(keep_glbs_dir(), ec);
  std::ofstream out(kept_name(name + ".glb"), std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
}

}  // namespace a3d::test
