"""The artist's rig: which armature and meshes to send, their GLB (Blender's own glTF exporter),
and how each bone's frame relates to its joint node in that GLB.

The relation is measured, not assumed: after exporting, each bone's pose matrix (armature space)
is compared with its joint node's world matrix in the file, giving one fixed correction per bone
(`BoneFrames`). The server's posed GLB moves the same nodes, so the posed bone is the posed node
times that correction. This covers bones whose axes are not glTF's (a Blender bone points along
its own Y), the Y-up/Z-up change and the armature object's own transform in one step."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from typing import Dict, List, Tuple

import bpy
from mathutils import Matrix

from . import glb


class RigError(Exception):
    """The selection cannot be sent; the message names the object and what is wrong."""


def _skinned_to(mesh: bpy.types.Object) -> List[bpy.types.Object]:
    return [m.object for m in mesh.modifiers if m.type == 'ARMATURE' and m.object is not None]


def selected_rig(context) -> Tuple[bpy.types.Object, List[bpy.types.Object]]:
    """The one selected armature and the meshes to send with it: the selected meshes, or when no
    mesh is selected, every mesh skinned to it."""
    selected = list(context.selected_objects)
    armatures = [o for o in selected if o.type == 'ARMATURE']
    if not armatures:
        raise RigError("no armature selected: select the rig's armature (and its skinned meshes)")
    if len(armatures) > 1:
        active = context.view_layer.objects.active
        if active is None or active.type != 'ARMATURE':
            names = ", ".join(sorted(a.name for a in armatures))
            raise RigError(f"{len(armatures)} armatures selected ({names}); make one of them active")
        armatures = [active]
    armature = armatures[0]
    meshes = [o for o in selected if o.type == 'MESH']
    for mesh in meshes:
        owners = _skinned_to(mesh)
        if not owners:
            raise RigError(f"mesh '{mesh.name}' is not skinned (no Armature modifier); deselect it")
        if armature not in owners:
            raise RigError(f"mesh '{mesh.name}' is skinned to armature '{owners[0].name}', "
                           f"not to '{armature.name}'")
    if not meshes:
        meshes = [o for o in context.view_layer.objects if o.type == 'MESH' and armature in _skinned_to(o)]
    if not meshes:
        raise RigError(f"armature '{armature.name}' has no skinned mesh to pose")
    return armature, meshes


def export_glb(context, armature, meshes, with_animations: bool) -> bytes:
    """The rig as GLB from Blender's glTF exporter, at the current frame; the artist's selection
    and active object are restored afterwards. Animations are only exported when the server needs
    them (a clip-frame check)."""
    view_layer = context.view_layer
    before = [o for o in view_layer.objects if o.select_get()]
    active = view_layer.objects.active
    handle, path = tempfile.mkstemp(prefix="articulate3d-", suffix=".glb")
    os.close(handle)
    try:
        for o in before:
            o.select_set(False)
        for o in [armature, *meshes]:
            o.select_set(True)
        view_layer.objects.active = armature
        bpy.ops.export_scene.gltf(
            filepath=path, export_format='GLB', use_selection=True, export_yup=True,
            export_skins=True, export_animations=with_animations, export_cameras=False,
            export_lights=False, export_extras=False, export_apply=False,
            export_current_frame=False)  # joints at rest: the server poses the rig from its rest
        with open(path, "rb") as f:
            return f.read()
    finally:
        for o in view_layer.objects:
            o.select_set(o in before)
        view_layer.objects.active = active
        os.unlink(path)


def _flat(m: Matrix) -> List[float]:
    return [m[r][c] for r in range(4) for c in range(4)]


def _matrix(values: List[float]) -> Matrix:
    return Matrix([values[r * 4:(r + 1) * 4] for r in range(4)])


@dataclass
class BoneFrames:
    """What applying a posed GLB to the armature needs from the moment of export: the armature's
    world matrix then, and per bone the correction from its joint node's frame to its own."""
    armature_world: Matrix
    corrections: Dict[str, Matrix]

    def to_json(self) -> str:
        return json.dumps({"armature_world": _flat(self.armature_world),
                           "corrections": {k: _flat(v) for k, v in self.corrections.items()}})

    @staticmethod
    def from_json(text: str) -> "BoneFrames":
        data = json.loads(text)
        return BoneFrames(_matrix(data["armature_world"]),
                          {k: _matrix(v) for k, v in data["corrections"].items()})


def measure_bone_frames(armature, exported: bytes) -> BoneFrames:
    """Per bone: correction = (joint node world, in Blender axes)⁻¹ · A · (bone rest matrix).

    The exporter writes the joints in their rest pose and the objects as they are at frame 0, so
    A, the armature's world matrix, is read back from the armature's own node in the file rather
    than from the scene (an animated armature object may be elsewhere at the current frame)."""
    doc = glb.read_json(exported)
    world = glb.world_matrices(doc)
    joints = glb.joint_nodes(doc)
    joint_indices = set(joints.values())
    own = [i for i, node in enumerate(doc.get("nodes", []))
           if node.get("name") == armature.name and i not in joint_indices]
    if not own:
        raise RigError(f"the exported GLB has no node for armature '{armature.name}'")
    to_blender = glb.GLTF_TO_BLENDER
    armature_world = to_blender @ world[own[0]] @ to_blender.inverted()
    corrections = {}
    for bone in armature.data.bones:
        index = joints.get(bone.name)
        if index is None:
            continue
        corrections[bone.name] = (to_blender @ world[index]).inverted_safe() @ armature_world @ bone.matrix_local
    if not corrections:
        raise RigError(f"the exported GLB has no joint named after a bone of '{armature.name}'")
    return BoneFrames(armature_world, corrections)
