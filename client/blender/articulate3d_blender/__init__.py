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
from bpy.app.handlers import persistent

from . import environment, jobs, operators, panel, properties


def _let_go_of_the_job():
    job = jobs.active()
    if job is not None:
        job.session.close()  # the job keeps running on the server; its scene can re-attach
        jobs._active = None


@persistent
def _before_file_load(*_):
    # Another file is coming: its armatures are not the job's, so the job is no longer followed
    # here (its record stays in the file that started it).
    _let_go_of_the_job()


def register():
    environment.restore_numpy_bool_alias()
    properties.register()
    operators.register()
    panel.register()
    jobs._previews = bpy.utils.previews.new()
    bpy.app.handlers.load_pre.append(_before_file_load)


def unregister():
    if _before_file_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_before_file_load)
    _let_go_of_the_job()
    if jobs._previews is not None:
        bpy.utils.previews.remove(jobs._previews)
        jobs._previews = None
    panel.unregister()
    operators.unregister()
    properties.unregister()
