"""The bridge between a JobSession (worker thread) and Blender: starts the job on the exported
rig (request.py builds the request), turns the job's events into the panel's status, the progress
indicator and the preview, and keys the result onto the armature when the job succeeds.

The running job is held here, one per Blender process: a worker thread cannot live in Blender
data, and the panel, the Cancel button and the modal operator all need the same one."""

from __future__ import annotations

import hashlib
import os
import tempfile
import traceback
import uuid
from typing import Callable, List, Optional

import bpy

from . import environment, errors, keyframes, rig
from .request import build_request, label
from .properties import preferences
from .session import Connection, JobSession

# Scripts (and the tests) may watch a job's progress: each is called on the main thread with an
# articulate3d_client.Progress, in the order the server sent them.
progress_listeners: List[Callable] = []

_active: Optional["ActiveJob"] = None
_previews = None  # bpy.utils.previews collection, created at register
PREVIEW_KEY = "articulate3d-preview"


class ActiveJob:
    def __init__(self, session: JobSession, armature_name: str, frames: rig.BoneFrames,
                 first_frame: int, label: str):
        self.session = session
        self.armature_name = armature_name
        self.frames = frames
        self.first_frame = first_frame
        self.label = label
        self.result = None
        self.error: Optional[BaseException] = None


def active() -> Optional[ActiveJob]:
    return _active


def connection(context) -> Connection:
    prefs = preferences(context)
    environment.prepare(bpy.path.abspath(prefs.site_packages) if prefs.site_packages else "")
    roots = None
    if prefs.use_tls and prefs.ca_file:
        path = bpy.path.abspath(prefs.ca_file)
        try:
            with open(path, "rb") as f:
                roots = f.read()
        except OSError as error:
            raise rig.RigError(f"cannot read the CA file '{path}': {error.strerror}") from None
    return Connection(prefs.address.strip(), prefs.token.strip(), prefs.use_tls, roots)


def _reset_status(status) -> None:
    status.running = True
    status.stage = status.phase = status.message = status.error = ""
    status.step = status.total = status.uploaded_bytes = 0
    status.eta_s = -1.0
    status.fraction = 0.0
    status.preview = ""


def start(context) -> ActiveJob:
    """Exports the selected rig and starts its job. Raises RigError, EnvironmentProblem."""
    global _active
    if _active is not None:
        raise rig.RigError(f"job {_active.session.job_id} is still running; cancel it first")
    settings = context.scene.articulate3d
    link = connection(context)
    armature, meshes = rig.selected_rig(context)
    job_id = "blender-" + uuid.uuid4().hex[:16]
    # The request first: a missing prompt or target folder is reported before the export runs.
    request = build_request(settings, "", job_id, bpy.path.clean_name(armature.name) + ".glb")
    exported = rig.export_glb(context, armature, meshes, with_animations=settings.mode == 'CLIP')
    frames = rig.measure_bone_frames(armature, exported)
    sha256 = hashlib.sha256(exported).hexdigest()
    request.asset.sha256 = sha256
    settings.job_id = job_id
    settings.job_sequence = 0
    settings.job_armature = armature.name
    settings.job_frames = frames.to_json()
    settings.job_first_frame = context.scene.frame_current
    settings.job_label = label(settings)
    session = JobSession(link, job_id)
    _active = ActiveJob(session, armature.name, frames, settings.job_first_frame, settings.job_label)
    _reset_status(context.window_manager.articulate3d_status)
    session.start(request, exported, sha256)
    return _active


def attach(context) -> ActiveJob:
    """Follows the scene's recorded job from the last event this scene saw."""
    global _active
    settings = context.scene.articulate3d
    if _active is not None:
        raise rig.RigError(f"job {_active.session.job_id} is already being followed")
    if not settings.job_id:
        raise rig.RigError("this scene has no job to re-attach to")
    if settings.job_armature not in bpy.data.objects:
        raise rig.RigError(f"the job's armature '{settings.job_armature}' is no longer in this file")
    session = JobSession(connection(context), settings.job_id)
    _active = ActiveJob(session, settings.job_armature, rig.BoneFrames.from_json(settings.job_frames),
                        settings.job_first_frame, settings.job_label)
    _reset_status(context.window_manager.articulate3d_status)
    session.attach(settings.job_sequence)
    return _active


def cancel() -> bool:
    if _active is None or _active.session.finished:
        return False
    _active.session.cancel()
    return True


def forget(context) -> None:
    settings = context.scene.articulate3d
    settings.job_id = settings.job_armature = settings.job_frames = settings.job_label = ""
    settings.job_sequence = 0


def _show_preview(status, image) -> None:
    """A Progress.preview (RGB8, row 0 at the top) as the panel's preview icon."""
    import numpy
    pb = environment.pb_module()
    if _previews is None or image.format != pb.Image.FORMAT_U8 or image.channels not in (3, 4):
        return
    expected = image.width * image.height * image.channels
    if len(image.data) != expected:
        return
    pixels = numpy.frombuffer(image.data, dtype=numpy.uint8).reshape(image.height, image.width, image.channels)
    rgba = numpy.ones((image.height, image.width, 4), dtype=numpy.float32)
    rgba[..., :3] = pixels[..., :3] / 255.0
    preview = _previews.get(PREVIEW_KEY) or _previews.new(PREVIEW_KEY)
    preview.image_size = (image.width, image.height)
    preview.image_pixels_float = rgba[::-1].ravel()  # Blender's rows start at the bottom
    status.preview = PREVIEW_KEY


def preview_icon() -> int:
    if _previews is None or PREVIEW_KEY not in _previews:
        return 0
    return _previews[PREVIEW_KEY].icon_id


def pump(context, timeout_s: float = 0.0) -> bool:
    """Applies the worker's updates to the status; returns True once the job's session ended."""
    job = _active
    if job is None:
        return True
    status = context.window_manager.articulate3d_status
    settings = context.scene.articulate3d
    client = environment.client_module()
    pb = environment.pb_module()
    for update in job.session.poll(timeout_s):
        if update.kind == "uploading":
            status.message = f"uploading the rig ({update.value / 1024:.0f} KiB)"
        elif update.kind == "uploaded":
            status.message = "uploaded"
            status.uploaded_bytes = update.value
        elif update.kind == "event":
            event = update.value
            if settings.job_id == event.job_id:
                settings.job_sequence = event.sequence
            if event.HasField("state"):
                status.message = pb.JobState.Name(event.state.state).replace("JOB_STATE_", "").lower()
            if event.HasField("progress"):
                p = event.progress
                status.stage, status.phase, status.step, status.total = p.stage, p.phase, p.step, p.total
                status.eta_s = p.eta_s
                if p.message:
                    status.message = p.message
                # The job's share done when the server knows its ETA, else the stage's.
                if p.eta_s >= 0 and p.elapsed_s + p.eta_s > 0:
                    status.fraction = p.elapsed_s / (p.elapsed_s + p.eta_s)
                elif p.total > 0:
                    status.fraction = min(1.0, p.step / p.total)
                if p.HasField("preview"):
                    _show_preview(status, p.preview)
                progress = client.progress_of(event)
                for listener in list(progress_listeners):
                    try:
                        listener(progress)
                    except Exception:  # a script's bug must not stop the job being followed
                        traceback.print_exc()
        elif update.kind == "result":
            job.result = update.value
        elif update.kind == "error":
            job.error = update.value
    _redraw(context)
    return job.session.finished


def _redraw(context) -> None:
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == 'VIEW_3D':
                area.tag_redraw()


def finish(context) -> bool:
    """Ends the job here: keys the result onto the armature (True), or shows why not (False)."""
    global _active
    job, _active = _active, None
    status = context.window_manager.articulate3d_status
    status.running = False
    if job is None:
        return False
    if job.error is not None or job.result is None:
        if job.error is None:
            status.error = "the job ended without a result"
        elif errors.is_cancelled(job.error):
            status.message = "cancelled"
            forget(context)
        else:
            status.error = errors.describe(job.error, job.session.connection.address)
            client = environment.client_module()
            grpc = environment.grpc_module()
            # A lost connection leaves the job running: keep its record to re-attach to.
            if not (isinstance(job.error, client.ServerError) and job.error.code == grpc.StatusCode.UNAVAILABLE
                    and context.scene.articulate3d.job_sequence > 0):
                forget(context)
        return False
    armature = bpy.data.objects.get(job.armature_name)
    if armature is None:
        status.error = f"the armature '{job.armature_name}' is gone; the result was not applied"
        forget(context)
        return False
    result = job.result
    posed = [result.posed_glb] + [more.posed_glb for more in result.more]
    step = context.scene.articulate3d.frame_step
    forget(context)  # the job is over whether or not its keys can be made
    action = keyframes.key_poses(armature, job.frames, posed, job.first_frame, step,
                                 name=f"A3D {job.label}"[:63])
    if context.scene.articulate3d.import_result:
        import_beside(context, armature, result.animated_glb if len(posed) > 1 and result.animated_glb
                      else result.posed_glb)
    status.message = (f"keyed {len(posed)} pose{'s' if len(posed) > 1 else ''} on action "
                      f"'{action.name}' from frame {job.first_frame}")
    return True


def import_beside(context, armature, data: bytes) -> None:
    """Imports the server's GLB with Blender's importer, next to the armature on its +X side."""
    environment.restore_numpy_bool_alias()
    handle, path = tempfile.mkstemp(prefix="articulate3d-result-", suffix=".glb")
    with os.fdopen(handle, "wb") as f:
        f.write(data)
    before = set(bpy.data.objects)
    try:
        bpy.ops.import_scene.gltf(filepath=path)
    finally:
        os.unlink(path)
    added = [o for o in bpy.data.objects if o not in before]
    width = max(armature.dimensions.x, *(o.dimensions.x for o in added), 1e-3)
    for o in added:
        if o.parent is None:
            o.location.x += 1.25 * width
