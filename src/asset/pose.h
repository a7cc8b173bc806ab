// Forward kinematics and linear-blend skinning on the CPU. Matrices are column-vector form
// (p' = M·p), as in glTF.
#pragma once

#include <vector>

#include "asset/model.h"

namespace a3d::asset {

using Matrices = std::vector<Eigen::Matrix4f, Eigen::aligned_allocator<Eigen::Matrix4f>>;

// Every node at its own rest TRS.
Pose rest_pose(const NodeTree& tree);

// Global (world) transform of every node under `pose`.
Matrices global_transforms(const NodeTree& tree, const Pose& pose);

// Per skin joint: jointGlobal × inverseBind, which takes a bind-space vertex to world space.
Matrices skinning_matrices(const Skeleton& skeleton, const Matrices& globals);

// glTF's joint matrices for one mesh node: inverse(meshGlobal) × jointGlobal × inverseBind.
Matrices joint_matrices(const Skeleton& skeleton, const Matrices& globals, int mesh_node);

// World-space skinned positions (and normals, if `normals_out` is given) of every vertex.
std::vector<Eigen::Vector3f> skin_positions(const SkinnedMesh& mesh, const Matrices& skinning,
                                            std::vector<Eigen::Vector3f>* normals_out = nullptr);

// Convenience: world-space vertices of `asset` under `pose`.
std::vector<Eigen::Vector3f> posed_vertices(const Asset& asset, const Pose& pose);

// World positions of the skin joints under `pose` (translation of each joint's global transform).
std::vector<Eigen::Vector3f> joint_positions(const Asset& asset, const Pose& pose);

// `pose` with the whole skeleton moved by the world-space rigid motion `motion` (rotation and
// translation only): every skeleton root's local transform is changed, so the joints below each
// follow, and rigs with several roots (IK controllers) move as one body. Scales are kept.
Pose moved_rigidly(const Asset& asset, const Pose& pose, const Eigen::Isometry3f& motion);

// `pose` turned by `turn` about the centre of the rest pose's bounding box, then raised or
// lowered so that its lowest vertex stands on the rest pose's floor (glTF is y-up).
Pose turned_on_floor(const Asset& asset, const Pose& pose, const Eigen::Quaternionf& turn);

Bounds bounds(const std::vector<Eigen::Vector3f>& points);

}  // namespace a3d::asset
