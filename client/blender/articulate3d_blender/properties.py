"""The add-on's settings. Connection settings (address, token, TLS) are add-on preferences, so
they live in Blender's user preferences and never in a .blend that may be shared; what a job
asks for and the record of the running job (to re-attach after a restart) are per scene and are
saved with the file; the live status is on the window manager (never saved)."""

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

ADDON = __package__


class Preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    address: StringProperty(name="Server", default="127.0.0.1:50051",
                            description="host:port of articulate3d-server")
    token: StringProperty(name="Token", subtype='PASSWORD', default="",
                          description="Bearer token the server was configured with (empty: none)")
    use_tls: BoolProperty(name="TLS", default=False, description="Connect over TLS")
    ca_file: StringProperty(name="CA file", subtype='FILE_PATH', default="",
                            description="PEM file of the CA that signed the server's certificate "
                                        "(empty: the system's roots)")
    site_packages: StringProperty(
        name="Python packages folder", subtype='DIR_PATH', default="",
        description="A site-packages folder holding grpcio and protobuf for Blender's Python version. "
                    "Empty: the system interpreter's folders, when its Python version matches Blender's")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "address")
        layout.prop(self, "token")
        row = layout.row()
        row.prop(self, "use_tls")
        sub = row.row()
        sub.active = self.use_tls
        sub.prop(self, "ca_file")
        layout.prop(self, "site_packages")


def preferences(context) -> Preferences:
    return context.preferences.addons[ADDON].preferences


class Prompt(bpy.types.PropertyGroup):
    text: StringProperty(name="Prompt", default="", description="The wanted pose, e.g. 'a fox sitting'")


class Settings(bpy.types.PropertyGroup):
    mode: EnumProperty(name="Mode", default='TEXT', items=(
        ('TEXT', "Text", "Pose from one or more prompts (diffusion on the server)"),
        ('IMAGES', "Images", "Pose to a folder of target views, one PNG per reference view"),
        ('CLIP', "Clip frame", "Pose to a frame of one of the rig's own animations (a check with a known answer)")))
    prompts: CollectionProperty(type=Prompt)
    prompt_index: IntProperty(default=0)
    source_prompt: StringProperty(name="Source", default="",
                                  description="Describes the rig at rest (empty: derived from its name)")
    steps: IntProperty(name="Steps", default=0, min=0, description="DDIM steps (0: server default)")
    seed: IntProperty(name="Seed", default=0, min=0)
    preview_every: IntProperty(name="Preview every", default=2, min=0,
                               description="A preview every k diffusion steps (0: none)")
    views: IntProperty(name="Views", default=0, min=0, description="Reference views (0: server default)")
    size: IntProperty(name="Size", default=0, min=0, description="View size in pixels (0: server default)")
    keypoint_method: EnumProperty(name="Keypoints", default='AUTO', items=(
        ('AUTO', "Auto", "The server chooses"), ('classical', "Classical", ""),
        ('features', "Diffusion features", ""), ('superanimal', "SuperAnimal", "")))
    images_dir: StringProperty(name="Target views", subtype='DIR_PATH', default="",
                               description="Folder of PNG target views, one per reference view, in name order")
    clip: StringProperty(name="Clip", default="", description="Name of the rig's animation to pose to")
    clip_time: FloatProperty(name="Time", default=0.5, min=0.0, unit='TIME_ABSOLUTE',
                             description="Seconds into the clip")
    frame_step: IntProperty(name="Frame step", default=10, min=1,
                            description="Frames between the keyframes of successive prompts")
    import_result: BoolProperty(name="Also import the posed GLB", default=False,
                                description="Import the server's posed rig beside the armature")

    # The job this scene started, kept in the .blend so that a reopened file can re-attach.
    job_id: StringProperty(default="")
    job_sequence: IntProperty(default=0)
    job_armature: StringProperty(default="")
    job_frames: StringProperty(default="")   # rig.BoneFrames as JSON
    job_first_frame: IntProperty(default=1)
    job_label: StringProperty(default="")


class Status(bpy.types.PropertyGroup):
    running: BoolProperty(default=False)
    stage: StringProperty(default="")
    phase: StringProperty(default="")
    step: IntProperty(default=0)
    total: IntProperty(default=0)
    eta_s: FloatProperty(default=-1.0)
    fraction: FloatProperty(default=0.0, min=0.0, max=1.0, subtype='FACTOR')
    message: StringProperty(default="")
    error: StringProperty(default="")
    uploaded_bytes: IntProperty(default=0)  # what the job had to upload (0: the server had the rig)
    server: StringProperty(default="")  # what the last server check found, one line per item
    preview: StringProperty(default="")  # key of the preview icon in the add-on's collection


CLASSES = (Preferences, Prompt, Settings, Status)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.articulate3d = PointerProperty(type=Settings)
    bpy.types.WindowManager.articulate3d_status = PointerProperty(type=Status)


def unregister():
    del bpy.types.WindowManager.articulate3d_status
    del bpy.types.Scene.articulate3d
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
