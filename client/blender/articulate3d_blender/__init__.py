"""Articulate3D for Blender: poses the selected rig from prompts (or target views, or a frame of
its own clip) on an articulate3d-server and keys the result onto the artist's own armature.
See README.md beside this package."""

bl_info = {
    "name": "Articulate3D",
    "author": "Articulate3D",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "3D View > Sidebar > Articulate3D",
    "description": "Pose the selected rig from a text prompt through an articulate3d-server",
    "category": "Animation",
}

import bpy
import bpy.utils.previews

from . import environment, jobs, operators, panel, properties


def register():
    environment.restore_numpy_bool_alias()
    properties.register()
    operators.register()
    panel.register()
    jobs._previews = bpy.utils.previews.new()


def unregister():
    job = jobs.active()
    if job is not None:
        job.session.close()  # the job keeps running on the server; the scene can re-attach
        jobs._active = None
    if jobs._previews is not None:
        bpy.utils.previews.remove(jobs._previews)
        jobs._previews = None
    panel.unregister()
    operators.unregister()
    properties.unregister()
