// Paths to shared test data and the build, and small helpers every test room uses.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace a3d::test {

// ../shared beside the repository (or $A3D_SHARED_DIR).
std::string shared_dir();
std::string shared_path(const std::string& relative);
std::string source_dir();
std::string binary_dir();
// A fresh empty directory under the system temp dir, removed at process exit. With
// A3D_KEEP_GLBS_DIR set, the GLBs left in it are first copied there for the glTF validator
// (scripts/validate-glbs).
std::string temp_dir(const std::string& prefix);
std::vector<unsigned char> read_file(const std::string& path);
// A GLB a test made in memory, kept under A3D_KEEP_GLBS_DIR (when set) for the validator.
void keep_glb(const std::vector<uint8_t>& bytes, const std::string& name);

}  // namespace a3d::test
