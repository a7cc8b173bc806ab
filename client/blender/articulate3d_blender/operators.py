"""The add-on's operators. Articulate and Re-attach are modal when run from the UI (a timer drains
the job's updates, so Blender stays responsive) and blocking when run from a script
(`bpy.ops.articulate3d.articulate()`, as in background mode, where no timer runs). Either way
the keyframes are made when the operator finishes, so one undo step takes them back."""

from __future__ import annotations

import bpy

from . import errors, jobs, keyframes
from .properties import preferences

TIMER_S = 0.1


def _fail(operator, context, error: BaseException):
    message = errors.describe(error, preferences(context).address)
    context.window_manager.articulate3d_status.error = message
    operator.report({'ERROR'}, message)
    return {'CANCELLED'}


class _FollowJob:
    """Shared by Articulate and Re-attach: follow the job until it ends, then apply it."""
    _timer = None

    def _begin(self, context):
        raise NotImplementedError

    def _end(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        try:
            applied = jobs.finish(context)
        except Exception as error:  # a result that cannot be applied is reported, not raised
            return _fail(self, context, error)
        status = wm.articulate3d_status
        if applied:
            self.report({'INFO'}, status.message)
            return {'FINISHED'}
        if status.error:
            self.report({'ERROR'}, status.error)
        else:
            self.report({'WARNING'}, status.message or "the job ended without a result")
        return {'CANCELLED'}

    def invoke(self, context, event):
        try:
            self._begin(context)
        except Exception as error:
            return _fail(self, context, error)
        wm = context.window_manager
        wm.progress_begin(0, 1000)
        self._timer = wm.event_timer_add(TIMER_S, window=context.window)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        if jobs.active() is None:  # let go of (another file was opened): nothing to apply here
            context.window_manager.event_timer_remove(self._timer)
            context.window_manager.progress_end()
            return {'CANCELLED'}
        try:
            done = jobs.pump(context)
        except Exception as error:
            jobs.active().error = error
            done = True
        context.window_manager.progress_update(int(1000 * context.window_manager.articulate3d_status.fraction))
        return self._end(context) if done else {'PASS_THROUGH'}

    def execute(self, context):
        try:
            self._begin(context)
        except Exception as error:
            return _fail(self, context, error)
        while True:
            try:
                if jobs.pump(context, timeout_s=TIMER_S):
                    break
            except Exception as error:
                jobs.active().error = error
                break
        return self._end(context)


class ARTICULATE3D_OT_articulate(_FollowJob, bpy.types.Operator):
    """Pose the selected rig on the server and key the result onto its armature"""
    bl_idname = "articulate3d.articulate"
    bl_label = "Articulate"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return jobs.active() is None

    def _begin(self, context):
        jobs.start(context)


class ARTICULATE3D_OT_reattach(_FollowJob, bpy.types.Operator):
    """Follow this scene's unfinished job again, from the last event it saw"""
    bl_idname = "articulate3d.reattach"
    bl_label = "Re-attach"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return jobs.active() is None and bool(context.scene.articulate3d.job_id)

    def _begin(self, context):
        jobs.attach(context)


class ARTICULATE3D_OT_cancel(bpy.types.Operator):
    """Cancel the running job on the server"""
    bl_idname = "articulate3d.cancel"
    bl_label = "Cancel"

    @classmethod
    def poll(cls, context):
        return jobs.active() is not None

    def execute(self, context):
        if jobs.cancel():
            context.window_manager.articulate3d_status.message = "cancelling"
        return {'FINISHED'}


class ARTICULATE3D_OT_forget(bpy.types.Operator):
    """Forget this scene's unfinished job (it keeps running on the server)"""
    bl_idname = "articulate3d.forget"
    bl_label = "Forget"

    def execute(self, context):
        jobs.forget(context)
        return {'FINISHED'}


class ARTICULATE3D_OT_check_server(bpy.types.Operator):
    """Ask the server which stages are serving and in which precision its model runs"""
    bl_idname = "articulate3d.check_server"
    bl_label = "Check server"

    def execute(self, context):
        status = context.window_manager.articulate3d_status
        status.server = status.error = ""
        try:
            with jobs.connection(context).open() as client:
                info = client.server_info(timeout_s=5.0)
        except Exception as error:
            return _fail(self, context, error)
        lines = [f"articulate3d-server {info.version} ({info.api_version})"]
        serving = [stage.name for stage in info.stages if stage.serving]
        lines.append("serving: " + (", ".join(serving) or "nothing"))
        for stage in info.stages:
            if not stage.serving and stage.name != "diagnostic":  # diagnostics are for operators
                lines.append(f"{stage.name} not serving: {stage.detail}")
        for model in info.models:
            lines.append(f"model {model.name}: {model.precision or '-'}"
                         + ("" if model.loaded else f" (not loaded: {model.detail})"))
        if not info.models:
            lines.append("no model: text mode is off")
        status.server = "\n".join(lines)
        self.report({'INFO'}, lines[0])
        return {'FINISHED'}


class ARTICULATE3D_OT_discard_action(bpy.types.Operator):
    """Remove the action Articulate3D made and give the armature its previous action back"""
    bl_idname = "articulate3d.discard_action"
    bl_label = "Discard action"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        o = context.active_object
        action = o.animation_data.action if o and o.type == 'ARMATURE' and o.animation_data else None
        return action is not None and keyframes.PREVIOUS_ACTION_KEY in action

    def execute(self, context):
        try:
            name = keyframes.discard(context.active_object)
        except ValueError as error:
            return _fail(self, context, error)
        self.report({'INFO'}, f"removed action '{name}'")
        return {'FINISHED'}


class ARTICULATE3D_OT_prompt_add(bpy.types.Operator):
    """Add a prompt (each prompt becomes one keyframe)"""
    bl_idname = "articulate3d.prompt_add"
    bl_label = "Add prompt"
    bl_options = {'INTERNAL'}

    def execute(self, context):
        settings = context.scene.articulate3d
        settings.prompts.add()
        settings.prompt_index = len(settings.prompts) - 1
        return {'FINISHED'}


class ARTICULATE3D_OT_prompt_remove(bpy.types.Operator):
    """Remove the selected prompt"""
    bl_idname = "articulate3d.prompt_remove"
    bl_label = "Remove prompt"
    bl_options = {'INTERNAL'}

    def execute(self, context):
        settings = context.scene.articulate3d
        if 0 <= settings.prompt_index < len(settings.prompts):
            settings.prompts.remove(settings.prompt_index)
            settings.prompt_index = max(0, settings.prompt_index - 1)
        return {'FINISHED'}


CLASSES = (ARTICULATE3D_OT_articulate, ARTICULATE3D_OT_reattach, ARTICULATE3D_OT_cancel,
           ARTICULATE3D_OT_forget, ARTICULATE3D_OT_check_server, ARTICULATE3D_OT_discard_action,
           ARTICULATE3D_OT_prompt_add, ARTICULATE3D_OT_prompt_remove)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)

