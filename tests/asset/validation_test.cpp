// Every validation rule of the loader, each on a crafted bad file: the error (or warning) must
// say what is wrong, with the right code, and nothing may crash.
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "asset/gltf_io.h"
#include "asset/pose.h"
#include "asset/sample.h"
#include "core/error.h"
#include "support/test_support.h"
#include "support/expect_error.h"

namespace a3d::asset {
namespace {

using nlohmann::json;

// A minimal valid rigged file: a quad of 4 vertices (2 triangles) on 2 joints, one clip.
struct Crafted {
  json j;
  std::vector<uint8_t> bin;

  // Byte offsets of each accessor's data in `bin`.
  static constexpr size_t kPositions = 0, kIndices = 48, kJoints = 60, kWeights = 92, kIbm = 156, kTimes = 284,
                          kRotations = 292, kSize = 324;

  Crafted() {
    bin.resize(kSize);
    const float pos[12] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0};
    const uint16_t idx[6] = {0, 1, 2, 2, 1, 3};
    const uint16_t joints[16] = {0, 1, 0, 0, 0, 1, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};
    const float weights[16] = {1, 0, 0, 0, 0.5f, 0.5f, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};
    float ibm[32] = {};
    for (int m = 0; m < 2; ++m)
      for (int d = 0; d < 4; ++d) ibm[16 * m + 5 * d] = 1;
    ibm[16 + 13] = -0.5f;  // joint 1 sits at y = 0.5
    const float times[2] = {0, 1};
    const float rot[8] = {0, 0, 0, 1, 0, 0, 0.7071068f, 0.7071068f};
    std::memcpy(&bin[kPositions], pos, sizeof pos);
    std::memcpy(&bin[kIndices], idx, sizeof idx);
    std::memcpy(&bin[kJoints], joints, sizeof joints);
    std::memcpy(&bin[kWeights], weights, sizeof weights);
    std::memcpy(&bin[kIbm], ibm, sizeof ibm);
    std::memcpy(&bin[kTimes], times, sizeof times);
    std::memcpy(&bin[kRotations], rot, sizeof rot);
    auto view = [](size_t off, size_t len) { return json{{"buffer", 0}, {"byteOffset", off}, {"byteLength", len}}; };
    j = {
        {"asset", {{"version", "2.0"}}},
        {"scene", 0},
        {"scenes", json::array({{{"nodes", {0, 1}}}})},
        {"nodes", json::array({{{"name", "quad"}, {"mesh", 0}, {"skin", 0}},
                               {{"name", "bone_a"}, {"children", {2}}},
                               {{"name", "bone_b"}, {"translation", {0, 0.5, 0}}}})},
        {"meshes", json::array({{{"primitives", json::array({{{"attributes", {{"POSITION", 0}, {"JOINTS_0", 2},
                                                                              {"WEIGHTS_0", 3}}},
                                                             {"indices", 1}}})}}})},
        {"skins", json::array({{{"joints", {1, 2}}, {"inverseBindMatrices", 4}}})},
        {"animations", json::array({{{"name", "bend"},
                                     {"samplers", json::array({{{"input", 5}, {"output", 6}}})},
                                     {"channels", json::array({{{"sampler", 0},
                                                                {"target", {{"node", 2}, {"path", "rotation"}}}}})}}})},
        {"buffers", json::array({{{"byteLength", kSize}}})},
        {"bufferViews", json::array({view(kPositions, 48), view(kIndices, 12), view(kJoints, 32), view(kWeights, 64),
                                     view(kIbm, 128), view(kTimes, 8), view(kRotations, 32)})},
        {"accessors", json::array({
                          {{"bufferView", 0}, {"componentType", 5126}, {"count", 4}, {"type", "VEC3"},
                           {"min", {0, 0, 0}}, {"max", {1, 1, 0}}},
                          {{"bufferView", 1}, {"componentType", 5123}, {"count", 6}, {"type", "SCALAR"}},
                          {{"bufferView", 2}, {"componentType", 5123}, {"count", 4}, {"type", "VEC4"}},
                          {{"bufferView", 3}, {"componentType", 5126}, {"count", 4}, {"type", "VEC4"}},
                          {{"bufferView", 4}, {"componentType", 5126}, {"count", 2}, {"type", "MAT4"}},
                          {{"bufferView", 5}, {"componentType", 5126}, {"count", 2}, {"type", "SCALAR"},
                           {"min", {0}}, {"max", {1}}},
                          {{"bufferView", 6}, {"componentType", 5126}, {"count", 2}, {"type", "VEC4"}},
                      })},
    };
  }

  template <typename T>
  void put(size_t offset, T value) {
    std::memcpy(&bin[offset], &value, sizeof value);
  }

  std::vector<uint8_t> glb(std::string text = "") const {
    if (text.empty()) text = j.dump();
    while (text.size() % 4) text += ' ';
    std::vector<uint8_t> out(12);
    auto u32 = [&](uint32_t v) {
      for (int i = 0; i < 4; ++i) out.push_back(uint8_t(v >> (8 * i)));
    };
    std::memcpy(out.data(), "glTF", 4);
    u32(uint32_t(text.size()));
    u32(0x4E4F534A);
    out.insert(out.end(), text.begin(), text.end());
    u32(uint32_t(bin.size()));
    u32(0x004E4942);
    out.insert(out.end(), bin.begin(), bin.end());
    const uint32_t version = 2, length = uint32_t(out.size());
    std::memcpy(&out[4], &version, 4);
    std::memcpy(&out[8], &length, 4);
    return out;
  }
};

void expect_bytes_error(const std::vector<uint8_t>& bytes, const std::string& fragment,
                        ErrorCode code = ErrorCode::kInvalidArgument, const LoadLimits& limits = {}) {
  test::expect_error(code, fragment, [&] { load_asset_bytes(bytes, "bad.glb", limits); });
}

TEST(Validation, TheCraftedFileIsValid) {
  const Crafted c;
  const Asset a = load_asset_bytes(c.glb(), "quad.glb");
  EXPECT_EQ(a.mesh.vertex_count(), 4u);
  EXPECT_EQ(a.mesh.triangle_count(), 2u);
  EXPECT_EQ(a.skeleton.joints.size(), 2u);
  EXPECT_EQ(a.skeleton.joints[1].parent, 0);
  EXPECT_EQ(a.clips.size(), 1u);
  EXPECT_TRUE(a.warnings.empty());
  EXPECT_EQ(a.name, "quad");
}

TEST(Validation, NotGltf) {
  const std::string text = "hello, this is not a model";
  expect_bytes_error({text.begin(), text.end()}, "not glTF");
  const std::string json_text = R"({"foo": 1})";
  expect_bytes_error({json_text.begin(), json_text.end()}, "not glTF: the JSON has no 'asset' object");
  Crafted c;
  c.j["asset"]["version"] = "1.0";
  expect_bytes_error(c.glb(), "not glTF 2.0");
}

TEST(Validation, TruncatedOrCorruptGlb) {
  const Crafted c;
  auto bytes = c.glb();
  expect_bytes_error({bytes.begin(), bytes.begin() + long(bytes.size() * 6 / 10)}, "truncated GLB");
  expect_bytes_error({bytes.begin(), bytes.begin() + 10}, "truncated GLB");
  auto bad_chunk = bytes;
  bad_chunk[16] = 'X';
  expect_bytes_error(bad_chunk, "corrupt GLB");
  expect_bytes_error(c.glb("{\"asset\": {\"version\": \"2.0\"}, \"nodes\": [ {,,] }"), "corrupt glTF");
  auto bad_version = bytes;
  bad_version[4] = 7;
  expect_bytes_error(bad_version, "GLB version 7");
  // The BIN chunk claims more than the file holds.
  auto long_bin = bytes;
  const size_t bin_len_at = 20 + (bytes.size() - 20 - 8 - Crafted::kSize);
  long_bin[bin_len_at + 1] = 0x7f;
  expect_bytes_error(long_bin, "truncated GLB");
  // Buffer byteLength larger than the BIN chunk.
  Crafted big;
  big.j["buffers"][0]["byteLength"] = 100000;
  expect_bytes_error(big.glb(), "exceeds the GLB BIN chunk");
}

TEST(Validation, NoSkinnedMesh) {
  Crafted c;
  c.j["nodes"][0].erase("skin");
  c.j.erase("skins");
  expect_bytes_error(c.glb(), "bad.glb has no skin: Articulate3D poses rigged meshes");
  Crafted no_mesh;
  no_mesh.j["nodes"][0].erase("mesh");
  expect_bytes_error(no_mesh.glb(), "Articulate3D poses rigged meshes");
}

// A skin.skeleton that is not a common root of the joints (what the Khronos validator reports as
// SKIN_SKELETON_INVALID, e.g. in the quaternius files) is accepted with a warning saying so; a
// proper root gives none.
TEST(Validation, ASkeletonNodeThatIsNotACommonRootIsAWarning) {
  Crafted c;
  c.j["skins"][0]["skeleton"] = 2;  // bone_b: bone_a, the other joint, is its parent, not under it
  const Asset a = load_asset_bytes(c.glb(), "quad.glb");
  ASSERT_EQ(a.warnings.size(), 1u);
  EXPECT_NE(a.warnings[0].find("SKIN_SKELETON_INVALID"), std::string::npos) << a.warnings[0];
  EXPECT_NE(a.warnings[0].find("1 of 2 are not under it"), std::string::npos) << a.warnings[0];
  Crafted rooted;
  rooted.j["skins"][0]["skeleton"] = 1;
  EXPECT_TRUE(load_asset_bytes(rooted.glb(), "quad.glb").warnings.empty());
}

// A mesh without a skin under a joint (a horn, an eye, a hat) is a rigid part of that joint:
// rendered, matched and posed with it (its vertices ride on the joint with weight 1). One that no
// joint carries stays out, with a warning.
TEST(Validation, UnskinnedMeshUnderAJointIsARigidPartOfIt) {
  Crafted c;
  c.j["meshes"].push_back({{"primitives", json::array({{{"attributes", {{"POSITION", 0}}}, {"indices", 1}}})}});
  c.j["nodes"].push_back({{"name", "horn"}, {"mesh", 1}, {"translation", {0, 0.25, 0}}});
  c.j["nodes"][2]["children"] = {3};  // under bone_b, which sits at y = 0.5
  const Asset a = load_asset_bytes(c.glb(), "horned.glb");
  EXPECT_TRUE(a.warnings.empty()) << a.warnings[0];
  ASSERT_EQ(a.mesh.vertex_count(), 8u);
  ASSERT_EQ(a.mesh.triangle_count(), 4u);
  const int bone_b = a.skeleton.find("bone_b");
  ASSERT_GE(bone_b, 0);
  for (size_t v = 4; v < 8; ++v) {
    EXPECT_EQ(a.mesh.joints[v][0], bone_b);
    EXPECT_FLOAT_EQ(a.mesh.weights[v][0], 1.0f);
  }
  // At rest the prop sits where the scene puts it: its own points moved up by 0.5 + 0.25.
  const auto rest = posed_vertices(a, rest_pose(a.tree));
  for (size_t v = 0; v < 4; ++v) EXPECT_LT((rest[4 + v] - (rest[v] + Eigen::Vector3f(0, 0.75f, 0))).norm(), 1e-5f) << v;
  // Turning bone_b turns the prop about bone_b's position, as the viewer of the glTF shows it.
  Pose bent = rest_pose(a.tree);
  const Eigen::Quaternionf turn(Eigen::AngleAxisf(float(M_PI / 2), Eigen::Vector3f::UnitZ()));
  bent.local[a.skeleton.joints[bone_b].node].rotation = turn;
  const auto posed = posed_vertices(a, bent);
  const Eigen::Vector3f pivot(0, 0.5f, 0);
  for (size_t v = 4; v < 8; ++v) EXPECT_LT((posed[v] - (pivot + turn * (rest[v] - pivot))).norm(), 1e-5f) << v;

  // The same mesh at the scene root: nothing would move it, so it stays out and says so.
  Crafted loose;
  loose.j["meshes"].push_back({{"primitives", json::array({{{"attributes", {{"POSITION", 0}}}, {"indices", 1}}})}});
  loose.j["nodes"].push_back({{"name", "rock"}, {"mesh", 1}});
  loose.j["scenes"][0]["nodes"].push_back(3);
  const Asset b = load_asset_bytes(loose.glb(), "rock.glb");
  EXPECT_EQ(b.mesh.vertex_count(), 4u);
  ASSERT_EQ(b.warnings.size(), 1u);
  EXPECT_NE(b.warnings[0].find("no joint above it"), std::string::npos) << b.warnings[0];
}

TEST(Validation, SeveralSkinsSayWhichIsUsed) {
  Crafted c;
  c.j["skins"].push_back(c.j["skins"][0]);
  c.j["skins"][1]["name"] = "second";
  c.j["nodes"].push_back({{"name", "copy"}, {"mesh", 0}, {"skin", 1}});
  c.j["scenes"][0]["nodes"].push_back(3);
  const Asset a = load_asset_bytes(c.glb(), "two.glb");
  ASSERT_FALSE(a.warnings.empty());
  EXPECT_NE(a.warnings[0].find("2 skins; using skin 0"), std::string::npos) << a.warnings[0];
  EXPECT_EQ(a.skeleton.skin, 0);
  EXPECT_EQ(a.mesh.vertex_count(), 4u);  // the mesh bound to the other skin is not merged in
}

TEST(Validation, JointCountOverTheLimit) {
  LoadLimits limits;
  limits.max_joints = 1;
  expect_bytes_error(Crafted().glb(), "has 2 joints, the limit is 1", ErrorCode::kResourceExhausted, limits);
}

TEST(Validation, IndicesOutOfRange) {
  Crafted c;
  c.put<uint16_t>(Crafted::kIndices + 2, 9);
  expect_bytes_error(c.glb(), "index 1 is 9, out of range for 4 vertices");
}

TEST(Validation, JointsOutOfRange) {
  Crafted c;
  c.put<uint16_t>(Crafted::kJoints + 8, 5);  // vertex 1, slot 0
  expect_bytes_error(c.glb(), "vertex 1 uses joint 5, out of range for the skin's 2 joints");
  Crafted node;
  node.j["skins"][0]["joints"] = {1, 7};
  expect_bytes_error(node.glb(), "joint 1 names node 7, which does not exist");
}

TEST(Validation, NanOrInfAnywhere) {
  Crafted pos;
  pos.put<float>(Crafted::kPositions + 4, std::numeric_limits<float>::quiet_NaN());
  expect_bytes_error(pos.glb(), "POSITION: element 0 of accessor 0 is NaN or infinite");
  Crafted ibm;
  ibm.put<float>(Crafted::kIbm + 64, std::numeric_limits<float>::infinity());
  expect_bytes_error(ibm.glb(), "inverseBindMatrices: element 1 of accessor 4 is NaN or infinite");
  Crafted weights;
  weights.put<float>(Crafted::kWeights, std::numeric_limits<float>::quiet_NaN());
  expect_bytes_error(weights.glb(), "WEIGHTS_0: element 0");
  Crafted anim;
  anim.put<float>(Crafted::kRotations + 20, std::numeric_limits<float>::infinity());
  expect_bytes_error(anim.glb(), "channel 0 output: element 1");
  Crafted node;
  std::string text = node.j.dump();
  const std::string from = "[0,0.5,0]";
  ASSERT_NE(text.find(from), std::string::npos);
  text.replace(text.find(from), from.size(), "[0,3e38,0]");
  expect_bytes_error(node.glb(text), "node 2 'bone_b' has a NaN, infinite or absurdly large transform");
}

TEST(Validation, WeightsAllZeroOrNegative) {
  Crafted c;
  c.put<float>(Crafted::kWeights + 32, 0.0f);  // vertex 2: its only weight
  expect_bytes_error(c.glb(), "vertex 2 has weights that are all zero");
  Crafted neg;
  neg.put<float>(Crafted::kWeights + 20, -0.5f);
  expect_bytes_error(neg.glb(), "vertex 1 has a negative weight");
}

TEST(Validation, WeightsAreRenormalised) {
  Crafted c;
  c.put<float>(Crafted::kWeights + 16, 3.0f);  // vertex 1: 3 and 0.5
  const Asset a = load_asset_bytes(c.glb(), "w.glb");
  EXPECT_FLOAT_EQ(a.mesh.weights[1][0], 3.0f / 3.5f);
  EXPECT_FLOAT_EQ(a.mesh.weights[1][1], 0.5f / 3.5f);
}

TEST(Validation, VertexAndTriangleCountsOverTheLimit) {
  LoadLimits v;
  v.max_vertices = 3;
  expect_bytes_error(Crafted().glb(), "more than 3 vertices", ErrorCode::kResourceExhausted, v);
  LoadLimits t;
  t.max_triangles = 1;
  expect_bytes_error(Crafted().glb(), "more than 1 triangles", ErrorCode::kResourceExhausted, t);
  LoadLimits b;
  b.max_bytes = 100;
  expect_bytes_error(Crafted().glb(), "the limit is 100", ErrorCode::kResourceExhausted, b);
  LoadLimits n;
  n.max_nodes = 2;
  expect_bytes_error(Crafted().glb(), "3 nodes, the limit is 2", ErrorCode::kResourceExhausted, n);
}

TEST(Validation, MissingInverseBindMatricesMeanIdentityWithAWarning) {
  Crafted c;
  c.j["skins"][0].erase("inverseBindMatrices");
  const Asset a = load_asset_bytes(c.glb(), "noibm.glb");
  ASSERT_EQ(a.warnings.size(), 1u);
  EXPECT_NE(a.warnings[0].find("no inverse bind matrices; using identity"), std::string::npos);
  EXPECT_EQ(a.skeleton.joints[1].inverse_bind, Eigen::Matrix4f::Identity());
}

TEST(Validation, AccessorAndBufferViewRanges) {
  Crafted count;
  count.j["accessors"][0]["count"] = 100;
  expect_bytes_error(count.glb(), "100 elements from byte 0 (stride 12) need 1200 bytes, bufferView 0 has 48");
  Crafted view;
  view.j["bufferViews"][6]["byteLength"] = 4000;
  expect_bytes_error(view.glb(), "bufferView 6: bytes 292..4292 lie outside buffer 0");
  Crafted missing;
  missing.j["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 42;
  expect_bytes_error(missing.glb(), "accessor 42 does not exist");
  Crafted stride;
  stride.j["bufferViews"][0]["byteStride"] = 4;
  expect_bytes_error(stride.glb(), "byteStride 4 is smaller than one element");
  Crafted image;
  image.j["images"] = json::array({{{"bufferView", 99}, {"mimeType", "image/png"}}});
  expect_bytes_error(image.glb(), "image 0: bufferView 99 does not exist");
}

TEST(Validation, BrokenHierarchy) {
  Crafted two_parents;
  two_parents.j["nodes"][0]["children"] = {2};
  expect_bytes_error(two_parents.glb(), "has two parents");
  Crafted cycle;
  cycle.j["nodes"][2]["children"] = {1};
  cycle.j["scenes"][0]["nodes"] = {0};
  expect_bytes_error(cycle.glb(), "cycle");
  Crafted child;
  child.j["nodes"][1]["children"] = {17};
  expect_bytes_error(child.glb(), "has child 17, which does not exist");
}

TEST(Validation, DeepJsonNesting) {
  Crafted c;
  std::string text = c.j.dump();
  text.insert(text.size() - 1, ",\"extras\":" + std::string(5000, '[') + std::string(5000, ']'));
  expect_bytes_error(c.glb(text), "nesting deeper than 64");
}

TEST(Validation, RequiredExtensionWeDoNotSupport) {
  Crafted c;
  c.j["extensionsRequired"] = {"KHR_draco_mesh_compression"};
  expect_bytes_error(c.glb(), "requires the glTF extension 'KHR_draco_mesh_compression'");
}

TEST(Validation, TextureOverTheSizeLimit) {
  SampleOptions small;
  small.texture_size = 64;
  LoadLimits limits;
  limits.max_texture_size = 32;
  expect_bytes_error(make_sample_glb(small), "image 0 is 64x64 pixels, the limit is 32", ErrorCode::kResourceExhausted,
                     limits);
}

// URIs: embedded only from bytes; from a file only relative paths inside its folder.
class UriPolicy : public ::testing::Test {
 protected:
  std::string dir = test::temp_dir("asset-uri");

  // Writes the crafted file as .gltf whose buffer is the external file `uri`, plus the .bin itself.
  std::string write(const std::string& uri) {
    Crafted c;
    c.j["buffers"][0]["uri"] = uri;
    std::ofstream(dir + "/buffer.bin", std::ios::binary).write(reinterpret_cast<const char*>(c.bin.data()), long(c.bin.size()));
    const std::string path = dir + "/model.gltf";
    std::ofstream(path) << c.j.dump();
    return path;
  }
};

TEST_F(UriPolicy, RelativeUriInsideTheFolderLoads) {
  const Asset a = load_asset_file(write("buffer.bin"));
  EXPECT_EQ(a.mesh.vertex_count(), 4u);
  std::filesystem::create_directory(dir + "/sub");
  std::filesystem::copy_file(dir + "/buffer.bin", dir + "/sub/b.bin");
  EXPECT_EQ(load_asset_file(write("sub/b.bin")).mesh.vertex_count(), 4u);
}

TEST_F(UriPolicy, EscapesAreRejected) {
  const auto rejected = [&](const std::string& uri, const std::string& fragment) {
    SCOPED_TRACE(uri);
    test::expect_invalid_argument(fragment, [&] { load_asset_file(write(uri)); });
  };
  rejected("../buffer.bin", "leaves the asset's folder");
  rejected("%2e%2e/buffer.bin", "leaves the asset's folder");
  rejected("/etc/passwd", "absolute URI");
  rejected("file:///etc/passwd", "has a scheme ('file:')");
  rejected("https://example.com/b.bin", "has a scheme");
  // A symlink inside the folder that points outside it.
  std::filesystem::create_symlink("/etc/hostname", dir + "/link.bin");
  rejected("link.bin", "corrupt glTF");
}

TEST_F(UriPolicy, BytesAllowOnlyEmbeddedData) {
  Crafted c;
  c.j["buffers"][0]["uri"] = "buffer.bin";
  const std::string text = c.j.dump();
  expect_bytes_error({text.begin(), text.end()}, "external URI 'buffer.bin' is not allowed when loading from bytes");
  Crafted img;
  img.j["images"] = json::array({{{"uri", "texture.png"}}});
  expect_bytes_error(img.glb(), "image 0: external URI 'texture.png' is not allowed");
}

TEST(Validation, MissingFileIsNotFound) {
  test::expect_error(ErrorCode::kNotFound, "does not exist", [] { load_asset_file("/nonexistent/asset.glb"); });
}

// Inputs the fuzzer once crashed or hung on, kept so the normal suite replays them.
TEST(Validation, FuzzRegressionsLoadOrFailCleanly) {
  const auto dir = std::filesystem::path(test::source_dir()) / "tests/asset/fuzz-regressions";
  size_t files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (!entry.is_regular_file() || entry.path().extension() == ".md") continue;
    ++files;
    const auto bytes = test::read_file(entry.path().string());
    const std::string name = entry.path().filename().string();
    if (name.rfind("seed-", 0) == 0) {  // the valid seeds must load
      const Asset a = load_asset_bytes(std::vector<uint8_t>(bytes.begin(), bytes.end()), name);
      EXPECT_EQ(a.mesh.vertex_count(), 4u) << name;
      EXPECT_EQ(a.clips.size(), 1u) << name;
      continue;
    }
    try {
      load_asset_bytes(std::vector<uint8_t>(bytes.begin(), bytes.end()), name);
    } catch (const Error&) {
      // a clear error is the expected outcome for most of them
    }
  }
  EXPECT_GT(files, 0u);
}

}  // namespace
}  // namespace a3d::asset
