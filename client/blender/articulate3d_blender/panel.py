"""The sidebar panel (3D view, N panel, tab "Articulate3D")."""

from __future__ import annotations

import textwrap

import bpy

from . import jobs, keyframes
from .properties import preferences


class ARTICULATE3D_UL_prompts(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        layout.prop(item, "text", text="", emboss=False, icon='OUTLINER_OB_ARMATURE')


def _lines(layout, text: str, alert: bool = False) -> None:
    """Labels do not wrap: long server messages are split into lines here."""
    column = layout.column(align=True)
    column.alert = alert
    for line in text.splitlines():
        for part in textwrap.wrap(line, 38) or [""]:
            column.label(text=part)


class ARTICULATE3D_PT_panel(bpy.types.Panel):
    bl_label = "Articulate3D"
    bl_idname = "ARTICULATE3D_PT_panel"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Articulate3D"

    def draw(self, context):
        layout = self.layout
        prefs = preferences(context)
        settings = context.scene.articulate3d
        status = context.window_manager.articulate3d_status
        job = jobs.active()

        if job is not None:
            box = layout.box()
            box.label(text=f"Job {job.session.job_id}", icon='TIME')
            if job.label:
                _lines(box, job.label)
            stage = status.stage or "waiting"
            if status.phase and status.phase != status.stage:
                stage += f" · {status.phase}"
            if status.total:
                stage += f"  {status.step}/{status.total}"
            box.label(text=stage, icon='SORTTIME')
            box.prop(status, "fraction", text="Progress", slider=True)
            if status.eta_s >= 0:
                box.label(text=f"about {status.eta_s:.0f} s left")
            if status.message:
                _lines(box, status.message)
            icon = jobs.preview_icon()
            if icon:
                box.template_icon(icon_value=icon, scale=6.0)
            box.operator("articulate3d.cancel", icon='CANCEL')
        elif settings.job_id:
            box = layout.box()
            box.label(text=f"Job {settings.job_id} did not finish here", icon='ERROR')
            if settings.job_label:
                box.label(text=settings.job_label)
            row = box.row()
            row.operator("articulate3d.reattach", icon='LINKED')
            row.operator("articulate3d.forget")
        elif status.message:
            _lines(layout.box(), status.message)

        if status.error:
            _lines(layout.box(), status.error, alert=True)

        box = layout.box()
        box.label(text="Server", icon='WORLD')
        box.prop(prefs, "address", text="")
        box.prop(prefs, "token")
        row = box.row()
        row.prop(prefs, "use_tls")
        sub = row.row()
        sub.active = prefs.use_tls
        sub.prop(prefs, "ca_file", text="")
        box.operator("articulate3d.check_server", icon='CHECKMARK')
        if status.server:
            _lines(box, status.server)

        box = layout.box()
        box.label(text="Pose", icon='ARMATURE_DATA')
        box.prop(settings, "mode", expand=True)
        if settings.mode == 'TEXT':
            row = box.row()
            row.template_list("ARTICULATE3D_UL_prompts", "", settings, "prompts", settings, "prompt_index", rows=3)
            column = row.column(align=True)
            column.operator("articulate3d.prompt_add", icon='ADD', text="")
            column.operator("articulate3d.prompt_remove", icon='REMOVE', text="")
            box.prop(settings, "source_prompt")
            row = box.row(align=True)
            row.prop(settings, "steps")
            row.prop(settings, "seed")
            box.prop(settings, "preview_every")
        elif settings.mode == 'IMAGES':
            box.prop(settings, "images_dir")
        else:
            armature = context.active_object
            if armature is not None and armature.type == 'ARMATURE' and armature.animation_data:
                box.prop_search(settings, "clip", armature.animation_data, "nla_tracks")
            else:
                box.prop(settings, "clip")
            box.prop(settings, "clip_time")
        row = box.row(align=True)
        row.prop(settings, "views")
        row.prop(settings, "size")
        box.prop(settings, "keypoint_method")
        box.prop(settings, "frame_step")
        box.prop(settings, "import_result")
        row = box.row()
        row.scale_y = 1.4
        row.enabled = job is None
        row.operator("articulate3d.articulate", icon='PLAY')

        armature = context.active_object
        if armature is not None and armature.type == 'ARMATURE' and armature.animation_data:
            action = armature.animation_data.action
            if action is not None and keyframes.PREVIOUS_ACTION_KEY in action:
                row = layout.row()
                row.label(text=f"Action: {action.name}")
                row.operator("articulate3d.discard_action", icon='TRASH', text="Discard")


CLASSES = (ARTICULATE3D_UL_prompts, ARTICULATE3D_PT_panel)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
