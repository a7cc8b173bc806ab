"""Screenshot of the add-on's panel mid-job (docs/images/blender_panel.png), with Blender's UI
drawn into a virtual X server. Not a CTest test (it needs xvfb: `scripts/setup --screenshot`):

    xvfb-run -a -s "-screen 0 1600x900x24" blender --factory-startup -p 0 0 1600 900 \\
        --enable-event-simulate --python tests/blender/screenshot.py -- docs/images/blender_panel.png

with the environment test_addon.py takes (A3D_ADDON_ZIP, A3D_SERVER_BINARY, A3D_SHARED_DIR or
A3D_SHARED_DIR_DEFAULT, BLENDER_USER_SCRIPTS, BLENDER_USER_CONFIG). It starts a server with the
seeded random tiny model, poses Fox.glb from two prompts through the modal operator (the UI
path), saves the window once the articulation's DDIM steps are under way, then checks that one
undo takes the new action back, and quits."""

import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import test_addon  # noqa: E402  (installs the add-on from the zip)

OUT = os.path.abspath(sys.argv[sys.argv.index("--") + 1])
state = {"phase": "start", "shot": False, "ticks": 0}
server = test_addon.Server("--model-dir", os.path.join(test_addon.SHARED_DIR, "goldens", "tiny"),
                           "--model-precision", "f32")


def view3d():
    window = bpy.context.window_manager.windows[0]
    for area in window.screen.areas:
        if area.type == 'VIEW_3D':
            region = next(r for r in area.regions if r.type == 'WINDOW')
            return window, area, region
    raise RuntimeError("no 3D view")


def finish(code):
    server.stop()
    if code:
        print(f"screenshot: {code}", file=sys.stderr)
    os._exit(1 if code else 0)


def tick():
    try:
        return step()
    except Exception as error:  # a GUI Blender would otherwise stay open
        import traceback
        traceback.print_exc()
        finish(f"{type(error).__name__}: {error}")


def step():
    state["ticks"] += 1
    if state["ticks"] > 3000:  # 300 s
        finish("timed out")
    window, area, region = view3d()
    status = bpy.context.window_manager.articulate3d_status
    if state["phase"] == "start":
        armature = test_addon.load_rig(test_addon.FOX)
        armature.location = (0, 0, 0)
        armature.rotation_euler = (0, 0, 0)
        armature.scale = (1, 1, 1)
        area.spaces.active.show_region_ui = True
        state["phase"] = "tab"
    elif state["phase"] == "tab":
        # Blender 3.4 has no API for the sidebar's active tab: Ctrl+wheel over its tabs steps
        # through its tabs (Item, Tool, View, then the add-ons'), as a user would.
        ui = next(r for r in area.regions if r.type == 'UI')
        # Over the tab strip at the sidebar's right edge, not over a field (Ctrl+wheel edits one).
        x, y = ui.x + ui.width - 8, ui.y + ui.height - 30
        window.event_simulate(type='MOUSEMOVE', value='NOTHING', x=x, y=y)
        window.event_simulate(type='ESC', value='PRESS')  # closes the splash screen
        window.event_simulate(type='ESC', value='RELEASE')
        window.event_simulate(type='MOUSEMOVE', value='NOTHING', x=x, y=y + 1)
        for _ in range(3):
            window.event_simulate(type='WHEELDOWNMOUSE', value='PRESS', x=x, y=y, ctrl=True)
        state["phase"] = "submit"
    elif state["phase"] == "submit":
        armature = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
        settings = bpy.context.scene.articulate3d
        settings.mode = 'TEXT'
        for text in ("a fox sitting", "a fox lying down"):
            settings.prompts.add().text = text
        settings.source_prompt = "a fox standing"
        settings.views = 2
        settings.steps = 24
        settings.keypoint_method = 'features'
        test_addon.configure(server.address)
        with bpy.context.temp_override(window=window, area=area, region=region):
            bpy.ops.articulate3d.check_server()
            bpy.ops.view3d.view_all(center=False)
            bpy.ops.ed.undo_push(message="rig loaded")  # the state one undo must come back to
            bpy.ops.articulate3d.articulate('INVOKE_DEFAULT')
        state["phase"] = "running"
        state["action"] = armature.animation_data.action.name
    elif state["phase"] == "running":
        if not state["shot"] and status.stage == "articulation" and status.step >= 6:
            with bpy.context.temp_override(window=window, area=area, region=region):
                bpy.ops.screen.screenshot(filepath=OUT)
            state["shot"] = True
            print(f"screenshot: saved {OUT} at {status.stage} {status.phase} {status.step}/{status.total}")
        if not status.running and test_addon.addon.jobs.active() is None:
            if not state["shot"]:
                finish("the job ended before the screenshot: " + (status.error or status.message))
            armature = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
            made = armature.animation_data.action.name if armature.animation_data.action else None
            if made is None or made == state["action"]:
                finish("no new action: " + (status.error or status.message))
            with bpy.context.temp_override(window=window, area=area, region=region):
                bpy.ops.ed.undo()
            armature = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
            now = armature.animation_data.action.name if armature.animation_data and armature.animation_data.action else None
            print(f"screenshot: after one undo the action is {now!r} (the job made {made!r})")
            finish(None if now == state["action"] else "undo did not take the action back")
    return 0.1


bpy.app.timers.register(tick, first_interval=1.0)
