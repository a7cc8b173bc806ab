"""Reading what the add-on needs from a GLB: its JSON, every node's world matrix and the joints.

Only the JSON chunk is parsed; the binary chunk (meshes, inverse bind matrices) is never needed,
because joints are compared through their node transforms."""

from __future__ import annotations

import json
import struct
from typing import Dict, List

from mathutils import Matrix, Quaternion

# glTF is Y-up, Blender Z-up. Blender's glTF exporter and importer map a glTF point (x, y, z) to
# Blender's (x, -z, y); this is that map as a matrix acting on glTF coordinates.
GLTF_TO_BLENDER = Matrix(((1, 0, 0, 0), (0, 0, -1, 0), (0, 1, 0, 0), (0, 0, 0, 1)))


class GlbError(Exception):
    pass


def read_json(data: bytes) -> dict:
    if len(data) < 20 or data[:4] != b"glTF":
        raise GlbError("not a GLB (no 'glTF' magic)")
    length, kind = struct.unpack_from("<II", data, 12)
    if kind != 0x4E4F534A or 20 + length > len(data):
        raise GlbError("the GLB's first chunk is not a complete JSON chunk")
    return json.loads(data[20:20 + length])


def local_matrix(node: dict) -> Matrix:
    if "matrix" in node:
        m = node["matrix"]  # column-major
        return Matrix([[m[c * 4 + r] for c in range(4)] for r in range(4)])
    t = node.get("translation", (0.0, 0.0, 0.0))
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    s = node.get("scale", (1.0, 1.0, 1.0))
    return (Matrix.Translation(t) @ Quaternion((w, x, y, z)).to_matrix().to_4x4()
            @ Matrix.Diagonal((s[0], s[1], s[2], 1.0)))


def world_matrices(doc: dict) -> List[Matrix]:
    nodes = doc.get("nodes", [])
    parent = [-1] * len(nodes)
    for i, node in enumerate(nodes):
        for child in node.get("children", []):
            parent[child] = i
    world: List[Matrix] = [None] * len(nodes)

    def resolve(i: int) -> Matrix:
        if world[i] is None:
            local = local_matrix(nodes[i])
            world[i] = local if parent[i] < 0 else resolve(parent[i]) @ local
        return world[i]

    for i in range(len(nodes)):
        resolve(i)
    return world


def joint_nodes(doc: dict) -> Dict[str, int]:
    """Joint name → node index, over every skin (Blender's exporter names joints after bones)."""
    nodes = doc.get("nodes", [])
    joints: Dict[str, int] = {}
    for skin in doc.get("skins", []):
        for index in skin.get("joints", []):
            name = nodes[index].get("name", "")
            if name:
                joints[name] = index
    return joints


def joint_world_matrices(data: bytes) -> Dict[str, Matrix]:
    """Every joint's world matrix in glTF space."""
    doc = read_json(data)
    world = world_matrices(doc)
    return {name: world[index] for name, index in joint_nodes(doc).items()}
