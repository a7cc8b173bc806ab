"""The ArticulateRequest the scene's settings ask for (text, target-image or clip-frame mode)."""

from __future__ import annotations

import os
import struct

import bpy

from . import environment
from .rig import RigError


def _png_size(data: bytes):
    if len(data) < 24 or data[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    return struct.unpack(">II", data[16:24])


def _target_images(folder: str):
    pb = environment.pb_module()
    path = bpy.path.abspath(folder)
    if not os.path.isdir(path):
        raise RigError(f"the target views folder '{path}' does not exist")
    names = sorted(n for n in os.listdir(path) if n.lower().endswith(".png"))
    if not names:
        raise RigError(f"the target views folder '{path}' has no PNG file")
    images = []
    for name in names:
        with open(os.path.join(path, name), "rb") as f:
            data = f.read()
        size = _png_size(data)
        if size is None:
            raise RigError(f"'{name}' in '{path}' is not a PNG file")
        images.append(pb.Image(width=size[0], height=size[1], format=pb.Image.FORMAT_PNG, data=data))
    if len({(i.width, i.height) for i in images}) != 1 or images[0].width != images[0].height:
        raise RigError(f"the target views in '{path}' must all be square and of one size")
    return images


def build_request(settings, sha256: str, job_id: str, filename: str):
    pb = environment.pb_module()
    request = pb.ArticulateRequest(steps=settings.steps, seed=settings.seed,
                                   preview_every=settings.preview_every,
                                   source_prompt=settings.source_prompt.strip())
    if settings.keypoint_method != 'AUTO':
        request.keypoint_method = settings.keypoint_method
    request.views.views = settings.views
    request.views.size = settings.size
    if settings.mode == 'TEXT':
        prompts = [p.text.strip() for p in settings.prompts if p.text.strip()]
        if not prompts:
            raise RigError("no prompt: type the wanted pose, e.g. 'a fox sitting'")
        request.prompt = prompts[0]
        request.more_prompts.extend(prompts[1:])
    elif settings.mode == 'IMAGES':
        images = _target_images(settings.images_dir)
        request.target_images.extend(images)
        request.views.views = len(images)
        request.views.size = images[0].width
    else:
        if not settings.clip:
            raise RigError("no clip: name one of the rig's animations")
        request.target_clip = settings.clip
        request.target_time = settings.clip_time
    request.options.job_id = job_id
    # The job must outlive Blender (closing it, a dropped connection): it is re-attached by id.
    request.options.keep_running_on_disconnect = True
    request.asset.sha256 = sha256
    request.asset.filename = filename
    return request


def label(settings) -> str:
    """What the job poses to, in a few words (the panel, the action's name)."""
    if settings.mode == 'TEXT':
        return "; ".join(p.text.strip() for p in settings.prompts if p.text.strip())
    if settings.mode == 'IMAGES':
        return f"targets {os.path.basename(os.path.normpath(bpy.path.abspath(settings.images_dir)))}"
    return f"{settings.clip} @ {settings.clip_time:g} s"
