"""Keys the server's posed GLBs onto the artist's armature: a new action, one keyframe per pose.

For each bone that is a joint of the posed GLB its posed matrix in armature space is
    P = A⁻¹ · C · G · K
(A the armature's world matrix at export, C glTF→Blender axes, G the joint node's posed world
matrix, K the bone's correction measured at export, rig.BoneFrames). Bones the GLB does not have
keep their current local transform. Each P becomes the bone's local (matrix_basis) transform
through Blender's own Bone.convert_local_to_pose, parents first, so the bone's inherit-rotation,
inherit-scale and local-location settings are honoured."""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence

import bpy
from mathutils import Matrix, Quaternion

from . import glb
from .rig import BoneFrames

PREVIOUS_ACTION_KEY = "articulate3d_previous_action"


def _bones_parents_first(armature) -> List[bpy.types.Bone]:
    order: List[bpy.types.Bone] = []

    def visit(bone):
        order.append(bone)
        for child in bone.children:
            visit(child)

    for bone in armature.data.bones:
        if bone.parent is None:
            visit(bone)
    return order


def local_transforms(armature, frames: BoneFrames, posed_glb: bytes) -> Dict[str, Matrix]:
    """Bone name → matrix_basis that puts the bone where the posed GLB puts its joint."""
    nodes = glb.joint_world_matrices(posed_glb)
    to_armature = frames.armature_world.inverted_safe() @ glb.GLTF_TO_BLENDER
    pose_matrix: Dict[str, Matrix] = {}
    basis: Dict[str, Matrix] = {}
    for bone in _bones_parents_first(armature):
        pose_bone = armature.pose.bones[bone.name]
        parent = bone.parent
        parent_kwargs = {}
        if parent is not None:
            parent_kwargs = dict(parent_matrix=pose_matrix[parent.name],
                                 parent_matrix_local=parent.matrix_local)
        node = nodes.get(bone.name)
        correction = frames.corrections.get(bone.name)
        if node is not None and correction is not None:
            target = to_armature @ node @ correction
            basis[bone.name] = bone.convert_local_to_pose(target, bone.matrix_local, invert=True,
                                                          **parent_kwargs)
            pose_matrix[bone.name] = target
        else:
            local = pose_bone.matrix_basis.copy()
            pose_matrix[bone.name] = bone.convert_local_to_pose(local, bone.matrix_local, **parent_kwargs)
    return basis


def _set_rotation(pose_bone, rotation: Quaternion, previous: Optional[Quaternion]) -> Quaternion:
    if previous is not None and rotation.dot(previous) < 0:
        rotation = -rotation  # the same rotation; keeps the curve from flipping between keys
    mode = pose_bone.rotation_mode
    if mode == 'QUATERNION':
        pose_bone.rotation_quaternion = rotation
    elif mode == 'AXIS_ANGLE':
        axis, angle = rotation.to_axis_angle()
        pose_bone.rotation_axis_angle = (angle, *axis)
    else:
        pose_bone.rotation_euler = rotation.to_euler(mode, pose_bone.rotation_euler)
    return rotation


def _rotation_path(pose_bone) -> str:
    return {'QUATERNION': "rotation_quaternion", 'AXIS_ANGLE': "rotation_axis_angle"}.get(
        pose_bone.rotation_mode, "rotation_euler")


def key_poses(armature, frames: BoneFrames, posed_glbs: Sequence[bytes], first_frame: int,
              frame_step: int, name: str) -> bpy.types.Action:
    """A new action on `armature` with one keyframe per posed GLB (at first_frame, +frame_step, …)
    on the rotations of the bones the GLBs pose, and on their locations where a pose moves them.
    The armature's previous action is remembered on the new one, so it can be discarded."""
    poses = [local_transforms(armature, frames, data) for data in posed_glbs]
    if not poses or not poses[0]:
        raise ValueError("the posed GLB has no joint named after a bone of the armature")
    animation = armature.animation_data or armature.animation_data_create()
    previous = animation.action
    action = bpy.data.actions.new(name)
    action[PREVIOUS_ACTION_KEY] = previous.name if previous else ""
    current = {pb.name: pb.matrix_basis.copy() for pb in armature.pose.bones}
    animation.action = action
    # Locations are keyed only on bones some pose moves (skeleton roots); the others keep theirs.
    # mathutils computes in float32: a bone "moved" when it moved by more than float32 noise
    # on the rig's own scale.
    extent = max((b.head_local.length + b.length for b in armature.data.bones), default=1.0)
    tolerance = 1e-5 * max(extent, 1e-9)
    moved = set()
    for pose in poses:
        for bone_name, basis in pose.items():
            location = basis.to_translation()
            if location.length > tolerance or (location - current[bone_name].to_translation()).length > tolerance:
                moved.add(bone_name)
    last_rotation: Dict[str, Quaternion] = {}
    for index, pose in enumerate(poses):
        frame = first_frame + index * frame_step
        for bone_name, basis in pose.items():
            pose_bone = armature.pose.bones[bone_name]
            location, rotation, _ = basis.decompose()
            last_rotation[bone_name] = _set_rotation(pose_bone, rotation, last_rotation.get(bone_name))
            pose_bone.keyframe_insert(_rotation_path(pose_bone), frame=frame, group=bone_name)
            if bone_name in moved:
                pose_bone.location = location
                pose_bone.keyframe_insert("location", frame=frame, group=bone_name)
    return action


def discard(armature) -> str:
    """Removes the add-on's action from the armature and puts the previous one back; returns the
    name of the removed action."""
    animation = armature.animation_data
    action = animation.action if animation else None
    if action is None or PREVIOUS_ACTION_KEY not in action:
        raise ValueError(f"the active action of '{armature.name}' was not made by Articulate3D")
    previous_name = action[PREVIOUS_ACTION_KEY]
    animation.action = bpy.data.actions.get(previous_name) if previous_name else None
    name = action.name
    bpy.data.actions.remove(action)
    return name
