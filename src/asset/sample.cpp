#include "asset/sample.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <random>

#include "asset/gltf_append.h"
#include "asset/gltf_io.h"
#include "core/error.h"

namespace a3d::asset {
namespace {

constexpr float kPi = 3.14159265358979f;

struct JointSpec {
  std::string name;
  std::string parent;        // empty for the root
  Eigen::Vector3f position;  // world, rest pose
};

// +Y up, facing +Z, feet on y = 0; x > 0 is the animal's left.
std::vector<JointSpec> skeleton_spec() {
  std::vector<JointSpec> j = {
      {"root", "", {0, 0, 0}},
      {"spine_1", "root", {0, 0.95f, -0.55f}},
      {"spine_2", "spine_1", {0, 0.98f, 0.0f}},
      {"spine_3", "spine_2", {0, 1.0f, 0.5f}},
      {"neck_1", "spine_3", {0, 1.08f, 0.72f}},
      {"neck_2", "neck_1", {0, 1.3f, 0.88f}},
      {"head", "neck_2", {0, 1.46f, 0.98f}},
      {"tail_1", "spine_1", {0, 1.0f, -0.78f}},
      {"tail_2", "tail_1", {0, 1.02f, -1.0f}},
      {"tail_3", "tail_2", {0, 1.0f, -1.22f}},
      {"tail_4", "tail_3", {0, 0.95f, -1.42f}},
  };
  for (const char* side : {"left", "right"}) {
    const float x = std::string(side) == "left" ? 0.2f : -0.2f;
    for (const char* end : {"front", "back"}) {
      const bool front = std::string(end) == "front";
      const float z = front ? 0.52f : -0.52f;
      const std::string base = std::string("leg_") + end + "_" + side + "_";
      j.push_back({base + "1", front ? "spine_3" : "spine_1", {x, 0.85f, z}});
      j.push_back({base + "2", base + "1", {x, 0.5f, z + (front ? 0.02f : -0.05f)}});
      j.push_back({base + "3", base + "2", {x, 0.14f, z}});
    }
  }
  return j;
}

int joint_index(const std::vector<JointSpec>& joints, const std::string& name) {
  for (size_t i = 0; i < joints.size(); ++i)
    if (name == joints[i].name) return int(i);
  internal_error("sample: no joint '{}'", name);
}

// A cross-section of a body tube: centre, half-width (x-ish) and half-height, and skin weights.
struct Station {
  Eigen::Vector3f center;
  float rx, ry;
  std::vector<std::pair<std::string, float>> weights;
};

struct MeshData {
  std::vector<float> positions, normals, uvs, weights;
  std::vector<uint32_t> joints, indices;
  size_t vertex_count() const { return positions.size() / 3; }
};

// One closed tube through the stations, with fan caps, mapped into atlas cell `cell` (3×3 grid).
void add_tube(MeshData& mesh, const std::vector<JointSpec>& skel, const std::vector<Station>& st, int cell,
              const SampleOptions& opt) {
  const int segs = opt.radial_segments;
  const float u0 = (cell % 3) / 3.0f, v0 = (cell / 3) / 3.0f, cw = 1.0f / 3.0f;
  // Arc length of the polyline, for ring placement and v.
  std::vector<float> arc(st.size(), 0.0f);
  for (size_t i = 1; i < st.size(); ++i) arc[i] = arc[i - 1] + (st[i].center - st[i - 1].center).norm();
  const float total = arc.back();
  const int rings = std::max(4, int(std::ceil(total * opt.rings_per_unit)));
  const uint32_t first = uint32_t(mesh.vertex_count());

  auto emit = [&](const Eigen::Vector3f& p, const Eigen::Vector2f& uv, const std::map<int, float>& w) {
    mesh.positions.insert(mesh.positions.end(), {p.x(), p.y(), p.z()});
    mesh.normals.insert(mesh.normals.end(), {0, 0, 0});
    mesh.uvs.insert(mesh.uvs.end(), {uv.x(), uv.y()});
    // Only joints that really pull: a zero weight on a joint index is what glTF validators flag
    // (ACCESSOR_JOINTS_USED_ZERO_WEIGHT); unused slots are joint 0 with weight 0.
    std::vector<std::pair<float, int>> top;
    for (auto [j, x] : w)
      if (x > 0) top.push_back({x, j});
    std::sort(top.rbegin(), top.rend());
    top.resize(std::min<size_t>(top.size(), 4));
    float sum = 0;
    for (auto& t : top) sum += t.first;
    for (int k = 0; k < 4; ++k) {
      mesh.joints.push_back(k < int(top.size()) ? uint32_t(top[k].second) : 0u);
      mesh.weights.push_back(k < int(top.size()) ? top[k].first / sum : 0.0f);
    }
  };
  auto weights_at = [&](size_t seg, float f) {
    std::map<int, float> w;
    for (auto& [n, x] : st[seg].weights) w[joint_index(skel, n)] += (1 - f) * x;
    for (auto& [n, x] : st[seg + 1].weights) w[joint_index(skel, n)] += f * x;
    return w;
  };

  Eigen::Vector3f prev_side = Eigen::Vector3f::UnitX();
  for (int r = 0; r <= rings; ++r) {
    const float s = total * r / rings;
    size_t seg = 0;
    while (seg + 2 < st.size() && arc[seg + 1] < s) ++seg;
    const float len = arc[seg + 1] - arc[seg];
    const float f = len > 0 ? std::clamp((s - arc[seg]) / len, 0.0f, 1.0f) : 0.0f;
    const Eigen::Vector3f c = (1 - f) * st[seg].center + f * st[seg + 1].center;
    const float rx = (1 - f) * st[seg].rx + f * st[seg + 1].rx, ry = (1 - f) * st[seg].ry + f * st[seg + 1].ry;
    // Tangent from neighbouring stations, smoothed at interior stations.
    Eigen::Vector3f tangent = (st[seg + 1].center - st[seg].center).normalized();
    // A side vector kept continuous along the tube (projected previous side).
    Eigen::Vector3f side = prev_side - prev_side.dot(tangent) * tangent;
    if (side.norm() < 1e-3f) side = Eigen::Vector3f::UnitY().cross(tangent);
    side.normalize();
    prev_side = side;
    const Eigen::Vector3f up = tangent.cross(side).normalized();
    const auto w = weights_at(seg, f);
    for (int k = 0; k <= segs; ++k) {
      const float a = 2 * kPi * k / segs;
      const Eigen::Vector3f p = c + rx * std::cos(a) * side + ry * std::sin(a) * up;
      emit(p, {u0 + cw * (0.02f + 0.96f * k / segs), v0 + cw * (0.02f + 0.96f * s / total)}, w);
    }
  }
  const uint32_t row = uint32_t(segs + 1);
  for (int r = 0; r < rings; ++r)
    for (int k = 0; k < segs; ++k) {
      const uint32_t a = first + r * row + k, b = a + 1, c = a + row, d = c + 1;
      mesh.indices.insert(mesh.indices.end(), {a, c, b, b, c, d});
    }
  // Caps: a centre vertex at each end, fanned to its ring.
  for (int end = 0; end < 2; ++end) {
    const Station& s = end ? st.back() : st.front();
    const Eigen::Vector3f dir = end ? (st.back().center - st[st.size() - 2].center).normalized()
                                    : (st.front().center - st[1].center).normalized();
    const uint32_t center = uint32_t(mesh.vertex_count());
    std::map<int, float> w;
    for (auto& [n, x] : s.weights) w[joint_index(skel, n)] += x;
    emit(s.center + 0.5f * std::min(s.rx, s.ry) * dir,
         {u0 + cw * 0.5f, v0 + cw * (end ? 0.99f : 0.01f)}, w);
    const uint32_t ring = first + (end ? rings : 0) * row;
    for (int k = 0; k < segs; ++k) {
      if (end) mesh.indices.insert(mesh.indices.end(), {center, ring + k, ring + k + 1});
      else mesh.indices.insert(mesh.indices.end(), {center, ring + k + 1, ring + k});
    }
  }
}

void compute_normals(MeshData& mesh) {
  auto pos = [&](uint32_t i) { return Eigen::Vector3f(mesh.positions[3 * i], mesh.positions[3 * i + 1], mesh.positions[3 * i + 2]); };
  std::vector<Eigen::Vector3f> n(mesh.vertex_count(), Eigen::Vector3f::Zero());
  for (size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
    const uint32_t a = mesh.indices[t], b = mesh.indices[t + 1], c = mesh.indices[t + 2];
    const Eigen::Vector3f fn = (pos(b) - pos(a)).cross(pos(c) - pos(a));
    n[a] += fn; n[b] += fn; n[c] += fn;
  }
  for (size_t v = 0; v < n.size(); ++v) {
    const Eigen::Vector3f u = n[v].norm() > 0 ? Eigen::Vector3f(n[v].normalized()) : Eigen::Vector3f::UnitY();
    for (int k = 0; k < 3; ++k) mesh.normals[3 * v + k] = u[k];
  }
}

MeshData build_body(const std::vector<JointSpec>& skel, const SampleOptions& opt) {
  MeshData mesh;
  using W = std::vector<std::pair<std::string, float>>;
  add_tube(mesh, skel, {
      {{0, 0.95f, -0.82f}, 0.14f, 0.16f, W{{"spine_1", 1}}},
      {{0, 0.95f, -0.62f}, 0.22f, 0.26f, W{{"spine_1", 1}}},
      {{0, 0.97f, -0.28f}, 0.24f, 0.28f, W{{"spine_1", 0.5f}, {"spine_2", 0.5f}}},
      {{0, 0.98f, 0.02f}, 0.25f, 0.29f, W{{"spine_2", 1}}},
      {{0, 1.0f, 0.3f}, 0.26f, 0.3f, W{{"spine_2", 0.5f}, {"spine_3", 0.5f}}},
      {{0, 1.0f, 0.6f}, 0.23f, 0.27f, W{{"spine_3", 1}}},
      {{0, 1.02f, 0.8f}, 0.13f, 0.15f, W{{"spine_3", 0.6f}, {"neck_1", 0.4f}}},
  }, 0, opt);
  add_tube(mesh, skel, {
      {{0, 1.02f, 0.62f}, 0.12f, 0.13f, W{{"spine_3", 0.5f}, {"neck_1", 0.5f}}},
      {{0, 1.16f, 0.78f}, 0.11f, 0.12f, W{{"neck_1", 1}}},
      {{0, 1.3f, 0.88f}, 0.1f, 0.11f, W{{"neck_1", 0.5f}, {"neck_2", 0.5f}}},
      {{0, 1.42f, 0.95f}, 0.12f, 0.13f, W{{"neck_2", 0.3f}, {"head", 0.7f}}},
      {{0, 1.5f, 1.05f}, 0.14f, 0.15f, W{{"head", 1}}},
      {{0, 1.47f, 1.22f}, 0.1f, 0.1f, W{{"head", 1}}},
      {{0, 1.42f, 1.36f}, 0.06f, 0.06f, W{{"head", 1}}},
      {{0, 1.4f, 1.42f}, 0.03f, 0.03f, W{{"head", 1}}},
  }, 1, opt);
  add_tube(mesh, skel, {
      {{0, 1.0f, -0.74f}, 0.07f, 0.07f, W{{"spine_1", 0.5f}, {"tail_1", 0.5f}}},
      {{0, 1.02f, -1.0f}, 0.06f, 0.06f, W{{"tail_1", 0.5f}, {"tail_2", 0.5f}}},
      {{0, 1.0f, -1.22f}, 0.05f, 0.05f, W{{"tail_2", 0.5f}, {"tail_3", 0.5f}}},
      {{0, 0.95f, -1.42f}, 0.04f, 0.04f, W{{"tail_3", 0.5f}, {"tail_4", 0.5f}}},
      {{0, 0.88f, -1.6f}, 0.02f, 0.02f, W{{"tail_4", 1}}},
  }, 2, opt);
  int cell = 3;
  for (const char* end : {"front", "back"})
    for (const char* side : {"left", "right"}) {
      const std::string b = std::string("leg_") + end + "_" + side + "_";
      const Eigen::Vector3f hip = skel[joint_index(skel, b + "1")].position;
      const Eigen::Vector3f knee = skel[joint_index(skel, b + "2")].position;
      const Eigen::Vector3f ankle = skel[joint_index(skel, b + "3")].position;
      const std::string body = std::string(end) == "front" ? "spine_3" : "spine_1";
      add_tube(mesh, skel, {
          {hip + Eigen::Vector3f(0, 0.1f, 0), 0.1f, 0.1f, W{{body, 0.5f}, {b + "1", 0.5f}}},
          {hip, 0.095f, 0.095f, W{{b + "1", 1}}},
          {knee, 0.07f, 0.07f, W{{b + "1", 0.5f}, {b + "2", 0.5f}}},
          {ankle, 0.055f, 0.055f, W{{b + "2", 0.5f}, {b + "3", 0.5f}}},
          {Eigen::Vector3f(ankle.x(), 0.06f, ankle.z() + 0.03f), 0.06f, 0.055f, W{{b + "3", 1}}},
          {Eigen::Vector3f(ankle.x(), 0.045f, ankle.z() + 0.13f), 0.045f, 0.04f, W{{b + "3", 1}}},
      }, cell++, opt);
    }
  for (float x : {0.07f, -0.07f})
    add_tube(mesh, skel, {
        {{x, 1.58f, 1.0f}, 0.05f, 0.03f, W{{"head", 1}}},
        {{x * 1.4f, 1.7f, 0.98f}, 0.03f, 0.018f, W{{"head", 1}}},
        {{x * 1.6f, 1.78f, 0.96f}, 0.008f, 0.006f, W{{"head", 1}}},
    }, cell++, opt);
  compute_normals(mesh);
  return mesh;
}

// Deterministic noise (our own mixing, so every platform gives the same texture).
struct Rng {
  std::mt19937 gen;
  explicit Rng(uint32_t seed) : gen(seed) {}
  float uniform() { return (gen() >> 8) * (1.0f / 16777216.0f); }
  float range(float a, float b) { return a + (b - a) * uniform(); }
};

struct ValueNoise {
  int cells;
  std::vector<float> lattice;
  ValueNoise(int c, Rng& rng) : cells(c), lattice(size_t(c + 1) * (c + 1)) {
    for (float& v : lattice) v = rng.uniform();
  }
  float at(float x, float y) const {  // x, y in [0, 1]
    const float fx = x * cells, fy = y * cells;
    const int ix = std::min(int(fx), cells - 1), iy = std::min(int(fy), cells - 1);
    float tx = fx - ix, ty = fy - iy;
    tx = tx * tx * (3 - 2 * tx);
    ty = ty * ty * (3 - 2 * ty);
    auto l = [&](int a, int b) { return lattice[size_t(b) * (cells + 1) + a]; };
    return (1 - ty) * ((1 - tx) * l(ix, iy) + tx * l(ix + 1, iy)) + ty * ((1 - tx) * l(ix, iy + 1) + tx * l(ix + 1, iy + 1));
  }
};

// A dense, high-contrast, non-repeating pattern: fBm fur, large patches, many spots, speckle.
std::vector<uint8_t> make_texture(int size, uint32_t seed) {
  Rng rng(seed);
  std::vector<ValueNoise> octaves;
  for (int c : {4, 9, 21, 47, 103}) octaves.emplace_back(c, rng);
  const ValueNoise hue_noise(6, rng);
  std::vector<float> img(size_t(size) * size * 3);
  const Eigen::Vector3f fur_a(0.85f, 0.6f, 0.3f), fur_b(0.35f, 0.2f, 0.1f), fur_c(0.95f, 0.92f, 0.85f);
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x) {
      const float u = (x + 0.5f) / size, v = (y + 0.5f) / size;
      float n = 0, amp = 0.5f, norm = 0;
      for (const auto& o : octaves) {
        n += amp * o.at(u, v);
        norm += amp;
        amp *= 0.6f;
      }
      n /= norm;
      const float h = hue_noise.at(u, v);
      const Eigen::Vector3f base = (h < 0.5f ? fur_a : fur_c) * (1 - std::abs(h - 0.5f)) + fur_b * std::abs(h - 0.5f);
      const Eigen::Vector3f c = base * (0.45f + 1.1f * n);
      for (int k = 0; k < 3; ++k) img[(size_t(y) * size + x) * 3 + k] = c[k];
    }
  auto blot = [&](float cx, float cy, float rx, float ry, float angle, const Eigen::Vector3f& col, float wobble) {
    const int r = int(std::ceil(std::max(rx, ry) * (1 + wobble))) + 1;
    const float ca = std::cos(angle), sa = std::sin(angle);
    const float phase = rng.range(0, 2 * kPi), lobes = float(3 + int(rng.range(0, 4)));
    for (int dy = -r; dy <= r; ++dy)
      for (int dx = -r; dx <= r; ++dx) {
        const int x = int(cx) + dx, y = int(cy) + dy;
        if (x < 0 || y < 0 || x >= size || y >= size) continue;
        const float px = (dx * ca + dy * sa) / rx, py = (-dx * sa + dy * ca) / ry;
        const float edge = 1 + wobble * std::sin(lobes * std::atan2(py, px) + phase);
        if (px * px + py * py <= edge * edge)
          for (int k = 0; k < 3; ++k) img[(size_t(y) * size + x) * 3 + k] = col[k];
      }
  };
  auto colour = [&]() {
    switch (int(rng.range(0, 5))) {
      case 0: return Eigen::Vector3f(0.05f, 0.04f, 0.03f);
      case 1: return Eigen::Vector3f(0.97f, 0.96f, 0.92f);
      case 2: return Eigen::Vector3f(rng.range(0.5f, 0.9f), rng.range(0.1f, 0.3f), rng.range(0.05f, 0.2f));
      case 3: return Eigen::Vector3f(rng.range(0.1f, 0.3f), rng.range(0.2f, 0.5f), rng.range(0.5f, 0.9f));
      default: return Eigen::Vector3f(rng.range(0, 1), rng.range(0, 1), rng.range(0, 1));
    }
  };
  const float s = size / 512.0f;
  for (int i = 0; i < 40; ++i)
    blot(rng.range(0, size), rng.range(0, size), s * rng.range(15, 45), s * rng.range(10, 35), rng.range(0, kPi),
         colour(), 0.3f);
  for (int i = 0; i < int(1800 * s * s); ++i)
    blot(rng.range(0, size), rng.range(0, size), s * rng.range(1.5f, 8), s * rng.range(1.5f, 6), rng.range(0, kPi),
         colour(), rng.range(0, 0.35f));
  std::vector<uint8_t> rgba(size_t(size) * size * 4);
  for (size_t p = 0; p < size_t(size) * size; ++p) {
    const float speckle = rng.range(-0.06f, 0.06f);
    for (int k = 0; k < 3; ++k) rgba[4 * p + k] = uint8_t(std::clamp(img[3 * p + k] + speckle, 0.0f, 1.0f) * 255 + 0.5f);
    rgba[4 * p + 3] = 255;
  }
  return rgba;
}

Eigen::Quaternionf axis_angle(const Eigen::Vector3f& axis, float degrees) {
  return Eigen::Quaternionf(Eigen::AngleAxisf(degrees * kPi / 180, axis.normalized()));
}

// Keyed tracks of one clip: per node, rotation keys (and translation keys for the root).
struct ClipTracks {
  std::string name;
  std::vector<float> times;
  std::map<int, std::vector<Eigen::Quaternionf>> rotations;  // node → one per time
  std::map<int, std::vector<Eigen::Vector3f>> translations;
};

ClipTracks walk_clip(const std::vector<JointSpec>& skel, int node_offset) {
  ClipTracks clip{"walk", {}, {}, {}};
  const int keys = 17;  // 1 s loop, 1/16 s apart; the last key equals the first
  for (int k = 0; k < keys; ++k) clip.times.push_back(k / 16.0f);
  auto node = [&](const std::string& n) { return joint_index(skel, n) + node_offset; };
  const Eigen::Vector3f X = Eigen::Vector3f::UnitX(), Y = Eigen::Vector3f::UnitY(), Z = Eigen::Vector3f::UnitZ();
  for (int k = 0; k < keys; ++k) {
    const float ph = 2 * kPi * (k % 16) / 16.0f;
    struct Leg { const char* name; float phase; };
    for (Leg leg : {Leg{"front_left", 0}, Leg{"back_right", 0}, Leg{"front_right", kPi}, Leg{"back_left", kPi}}) {
      const std::string b = std::string("leg_") + leg.name + "_";
      const float p = ph + leg.phase;
      const bool front = std::string(leg.name).rfind("front", 0) == 0;
      clip.rotations[node(b + "1")].push_back(axis_angle(X, 28 * std::sin(p)));
      const float lift = std::max(0.0f, std::cos(p));  // knee bends while the leg swings forward
      clip.rotations[node(b + "2")].push_back(axis_angle(X, front ? -35 * lift : 40 * lift));
      clip.rotations[node(b + "3")].push_back(axis_angle(X, front ? 20 * lift : -25 * lift));
    }
    for (int t = 1; t <= 4; ++t)
      clip.rotations[node("tail_" + std::to_string(t))].push_back(axis_angle(Y, 14 * std::sin(ph - 0.6f * t)));
    clip.rotations[node("spine_2")].push_back(axis_angle(Z, 3 * std::sin(ph)));
    clip.rotations[node("neck_1")].push_back(axis_angle(X, 6 * std::sin(2 * ph)));
    clip.rotations[node("head")].push_back(axis_angle(X, -5 * std::sin(2 * ph)));
    clip.translations[node("root")].push_back(Eigen::Vector3f(0, 0.025f * std::cos(2 * ph), 0));
  }
  return clip;
}

ClipTracks sit_clip(const std::vector<JointSpec>& skel, int node_offset) {
  ClipTracks clip{"sit", {}, {}, {}};
  const int keys = 9;
  auto node = [&](const std::string& n) { return joint_index(skel, n) + node_offset; };
  const Eigen::Vector3f X = Eigen::Vector3f::UnitX(), Y = Eigen::Vector3f::UnitY();
  for (int k = 0; k < keys; ++k) {
    const float t = k / float(keys - 1);
    clip.times.push_back(t);
    const float a = t * t * (3 - 2 * t);  // ease in and out
    clip.rotations[node("spine_1")].push_back(axis_angle(X, -32 * a));
    for (const char* side : {"left", "right"}) {
      const std::string back = std::string("leg_back_") + side + "_";
      const std::string front = std::string("leg_front_") + side + "_";
      clip.rotations[node(back + "1")].push_back(axis_angle(X, -45 * a));
      clip.rotations[node(back + "2")].push_back(axis_angle(X, 105 * a));
      clip.rotations[node(back + "3")].push_back(axis_angle(X, -28 * a));
      clip.rotations[node(front + "1")].push_back(axis_angle(X, 30 * a));
      clip.rotations[node(front + "2")].push_back(axis_angle(X, 0));
    }
    clip.rotations[node("neck_1")].push_back(axis_angle(X, 22 * a));
    clip.rotations[node("head")].push_back(axis_angle(X, 8 * a));
    clip.rotations[node("tail_1")].push_back(axis_angle(X, 35 * a));
    clip.rotations[node("tail_2")].push_back(axis_angle(Y, 20 * a));
    clip.translations[node("root")].push_back(Eigen::Vector3f(0, -0.32f * a, -0.08f * a));
  }
  return clip;
}

void add_clip(tinygltf::Model& model, const ClipTracks& clip) {
  tinygltf::Animation anim;
  anim.name = clip.name;
  const int times = append_float_accessor(model, 0, clip.times, TINYGLTF_TYPE_SCALAR, true);
  auto add = [&](int node, const char* path, const std::vector<float>& values, int type) {
    append_linear_channel(model, anim, times, node, path, values, type);
  };
  for (const auto& [node, qs] : clip.rotations) {
    std::vector<float> v;
    for (const auto& q : qs) v.insert(v.end(), {q.x(), q.y(), q.z(), q.w()});
    add(node, "rotation", v, TINYGLTF_TYPE_VEC4);
  }
  for (const auto& [node, ts] : clip.translations) {
    // Keys are offsets from the rest translation.
    std::vector<float> v;
    const auto& rest = model.nodes[node].translation;
    for (const auto& t : ts)
      v.insert(v.end(), {float(rest.empty() ? 0 : rest[0]) + t.x(), float(rest.empty() ? 0 : rest[1]) + t.y(),
                         float(rest.empty() ? 0 : rest[2]) + t.z()});
    add(node, "translation", v, TINYGLTF_TYPE_VEC3);
  }
  model.animations.push_back(anim);
}

}  // namespace

std::vector<uint8_t> make_sample_glb(const SampleOptions& opt) {
  if (opt.texture_size < 4 || opt.texture_size > 4096 || opt.radial_segments < 3 || opt.radial_segments > 256 ||
      opt.rings_per_unit < 1 || opt.rings_per_unit > 1000)
    invalid_argument("sample: texture {} px, {} radial segments, {} rings/unit is outside the supported range",
                     opt.texture_size, opt.radial_segments, opt.rings_per_unit);
  const std::vector<JointSpec> skel = skeleton_spec();
  const MeshData body = build_body(skel, opt);

  tinygltf::Model model;
  model.asset.version = "2.0";
  model.asset.generator = "Articulate3D sample quadruped";
  model.buffers.emplace_back();

  // Node 0 is the mesh; nodes 1.. are the joints in skeleton_spec order.
  constexpr int kJointOffset = 1;
  tinygltf::Node mesh_node;
  mesh_node.name = "quadruped";
  mesh_node.mesh = 0;
  mesh_node.skin = 0;
  model.nodes.push_back(mesh_node);
  for (size_t j = 0; j < skel.size(); ++j) {
    tinygltf::Node n;
    n.name = skel[j].name;
    const Eigen::Vector3f parent = !skel[j].parent.empty() ? skel[joint_index(skel, skel[j].parent)].position : Eigen::Vector3f::Zero();
    const Eigen::Vector3f t = skel[j].position - parent;
    if (!t.isZero()) n.translation = {t.x(), t.y(), t.z()};
    model.nodes.push_back(n);
  }
  for (size_t j = 0; j < skel.size(); ++j)
    if (!skel[j].parent.empty()) model.nodes[joint_index(skel, skel[j].parent) + kJointOffset].children.push_back(int(j) + kJointOffset);

  tinygltf::Primitive prim;
  prim.mode = TINYGLTF_MODE_TRIANGLES;
  prim.material = 0;
  prim.attributes["POSITION"] = append_float_accessor(model, 0, body.positions, TINYGLTF_TYPE_VEC3, true, TINYGLTF_TARGET_ARRAY_BUFFER);
  prim.attributes["NORMAL"] = append_float_accessor(model, 0, body.normals, TINYGLTF_TYPE_VEC3, false, TINYGLTF_TARGET_ARRAY_BUFFER);
  prim.attributes["TEXCOORD_0"] = append_float_accessor(model, 0, body.uvs, TINYGLTF_TYPE_VEC2, false, TINYGLTF_TARGET_ARRAY_BUFFER);
  prim.attributes["JOINTS_0"] = append_uint_accessor(model, 0, body.joints, TINYGLTF_TYPE_VEC4,
                                                     TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT, TINYGLTF_TARGET_ARRAY_BUFFER);
  prim.attributes["WEIGHTS_0"] = append_float_accessor(model, 0, body.weights, TINYGLTF_TYPE_VEC4, false, TINYGLTF_TARGET_ARRAY_BUFFER);
  prim.indices = append_uint_accessor(model, 0, body.indices, TINYGLTF_TYPE_SCALAR, TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT,
                                      TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER);
  tinygltf::Mesh mesh;
  mesh.name = "quadruped";
  mesh.primitives.push_back(prim);
  model.meshes.push_back(mesh);

  tinygltf::Skin skin;
  skin.name = "quadruped_rig";
  skin.skeleton = kJointOffset;
  std::vector<float> ibm;
  for (size_t j = 0; j < skel.size(); ++j) {
    skin.joints.push_back(int(j) + kJointOffset);
    Eigen::Matrix4f inv = Eigen::Matrix4f::Identity();
    inv.topRightCorner<3, 1>() = -skel[j].position;  // joints carry no rotation at rest
    for (int k = 0; k < 16; ++k) ibm.push_back(inv(k % 4, k / 4));
  }
  skin.inverseBindMatrices = append_float_accessor(model, 0, ibm, TINYGLTF_TYPE_MAT4, false);
  model.skins.push_back(skin);

  const std::vector<uint8_t> png = encode_png(opt.texture_size, opt.texture_size, make_texture(opt.texture_size, opt.seed));
  tinygltf::Image image;
  image.name = "quadruped_pattern";
  image.mimeType = "image/png";
  image.bufferView = append_buffer_view(model, 0, png.data(), png.size());
  model.images.push_back(image);
  tinygltf::Sampler sampler;
  sampler.magFilter = TINYGLTF_TEXTURE_FILTER_LINEAR;
  sampler.minFilter = TINYGLTF_TEXTURE_FILTER_LINEAR_MIPMAP_LINEAR;
  model.samplers.push_back(sampler);
  tinygltf::Texture texture;
  texture.source = 0;
  texture.sampler = 0;
  model.textures.push_back(texture);
  tinygltf::Material material;
  material.name = "quadruped_fur";
  material.pbrMetallicRoughness.baseColorTexture.index = 0;
  material.pbrMetallicRoughness.metallicFactor = 0.0;
  material.pbrMetallicRoughness.roughnessFactor = 0.9;
  model.materials.push_back(material);

  add_clip(model, walk_clip(skel, kJointOffset));
  add_clip(model, sit_clip(skel, kJointOffset));

  tinygltf::Scene scene;
  scene.name = "quadruped";
  scene.nodes = {0, kJointOffset};
  model.scenes.push_back(scene);
  model.defaultScene = 0;
  return write_glb(model);
}

std::vector<uint8_t> make_sample_glb() { return make_sample_glb(SampleOptions{}); }

Asset make_sample_asset() { return load_asset_bytes(make_sample_glb(), "quadruped.glb"); }

}  // namespace a3d::asset
