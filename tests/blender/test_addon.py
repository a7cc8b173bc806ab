"""The Blender add-on against a real articulate3d-server on 127.0.0.1, inside headless Blender:

    blender -b --factory-startup --python-exit-code 1 --python test_addon.py -- TestCase[.test]

Run by CTest with A3D_ADDON_ZIP (the packaged add-on), A3D_SERVER_BINARY and A3D_SHARED_DIR_DEFAULT in
the environment and BLENDER_USER_SCRIPTS/BLENDER_USER_CONFIG pointing into the build tree, so
installing the zip never touches the user's Blender. Assets come from ../shared/assets through
Blender's own glTF importer. The reference pose is the server's posed GLB, fetched separately
with the Python client and put through forward kinematics here (numpy, not the add-on's code);
it is compared with the armature as Blender evaluates the new action, in world space."""

import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import unittest

import bpy
import numpy

ADDON = "articulate3d_blender"
FOX = "khronos/Fox.glb"
SHEEP = "quaternius/Sheep.glb"
SHEEP_WALK = "AnimalArmature|AnimalArmature|AnimalArmature|Walk"


SHARED_DIR = os.environ.get("A3D_SHARED_DIR") or os.environ["A3D_SHARED_DIR_DEFAULT"]


def shared(path):
    return os.path.join(SHARED_DIR, "assets", path)


def install_addon():
    bpy.ops.preferences.addon_install(filepath=os.environ["A3D_ADDON_ZIP"], overwrite=True)
    bpy.ops.preferences.addon_enable(module=ADDON)
    return sys.modules[ADDON]


addon = install_addon()
from articulate3d_blender import environment  # noqa: E402  (importable once installed)

environment.prepare()
from articulate3d_client import Client, progress_of as client_progress  # noqa: E402  (the zip's copy)
from articulate3d.v1 import articulate3d_pb2 as pb  # noqa: E402


def read(path):
    if not os.path.exists(path):
        return ""
    with open(path) as f:
        return f.read().strip()


class Server:
    """A real server process on a free loopback port (the Python client tests' pattern)."""

    def __init__(self, *args):
        self.dir = tempfile.mkdtemp(prefix="a3d-blender-")
        port_file = os.path.join(self.dir, "port")
        self.log_path = os.path.join(self.dir, "log")
        self.log = open(self.log_path, "wb")
        self.process = subprocess.Popen(
            [os.environ["A3D_SERVER_BINARY"], "--listen", "127.0.0.1:0", "--port-file", port_file,
             "--data-dir", os.path.join(self.dir, "store"), *args], stdout=self.log, stderr=self.log)
        deadline = time.monotonic() + 60
        while not read(port_file):
            if time.monotonic() > deadline or self.process.poll() is not None:
                raise RuntimeError("the server did not start:\n" + read(self.log_path))
            time.sleep(0.02)
        self.address = "127.0.0.1:" + read(port_file)

    def stop(self):
        self.process.send_signal(signal.SIGTERM)
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.log.close()
        shutil.rmtree(self.dir, ignore_errors=True)


# ------------------------------------------------------------------------------------------------
# The reference: forward kinematics of a GLB's nodes, then glTF (Y-up) → Blender (Z-up) axes.

def glb_json(data):
    length = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + length])


def quaternion_matrix(x, y, z, w):
    return numpy.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def node_matrix(node):
    if "matrix" in node:
        return numpy.array(node["matrix"], dtype=float).reshape(4, 4).T
    m = numpy.eye(4)
    m[:3, :3] = quaternion_matrix(*node.get("rotation", (0, 0, 0, 1))) * numpy.array(node.get("scale", (1, 1, 1)))
    m[:3, 3] = node.get("translation", (0, 0, 0))
    return m


GLTF_TO_BLENDER = numpy.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)


def joint_worlds_blender(data):
    """Joint name → world matrix of every skin joint of a GLB, mapped to Blender's axes (the node's
    own axes are left as they are: only positions and changes of orientation are comparable)."""
    doc = glb_json(data)
    nodes = doc["nodes"]
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}

    def world(i):
        m = node_matrix(nodes[i])
        return world(parent[i]) @ m if i in parent else m

    return {nodes[j]["name"]: GLTF_TO_BLENDER @ world(j) for skin in doc["skins"] for j in skin["joints"]}


def joint_positions_blender(data):
    """Joint name → world position (Blender axes) of every skin joint of a GLB."""
    return {name: m[:3, 3] for name, m in joint_worlds_blender(data).items()}


def rest_glb(armature):
    """The rig as the add-on sends it (joints at rest, the same for every mode)."""
    meshes = [o for o in bpy.data.objects if o.type == 'MESH'
              and any(m.type == 'ARMATURE' and m.object == armature for m in o.modifiers)]
    return addon.rig.export_glb(bpy.context, armature, meshes, with_animations=False)


# ------------------------------------------------------------------------------------------------

def clear_scene():
    for collection in (bpy.data.objects, bpy.data.armatures, bpy.data.meshes, bpy.data.actions,
                       bpy.data.materials, bpy.data.images):
        for item in list(collection):
            collection.remove(item)
    bpy.context.scene.articulate3d.prompts.clear()


def load_rig(asset):
    """Imports `asset` with Blender's importer, then moves, turns and scales the armature's
    top-level object so that its own transform is part of every conversion. Returns the armature."""
    clear_scene()
    bpy.ops.import_scene.gltf(filepath=shared(asset))
    armature = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    top = armature
    while top.parent is not None:
        top = top.parent
    top.location = (0.4, -0.3, 0.2)
    top.rotation_euler = (0.3, -0.2, 0.9)
    top.scale = (1.7, 1.7, 1.7)
    bpy.context.view_layer.update()
    select(armature)
    return armature


def select(*objects):
    for o in bpy.context.view_layer.objects:
        o.select_set(o in objects)
    bpy.context.view_layer.objects.active = objects[0]


def world_diagonal(armature):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    points = []
    for o in bpy.data.objects:
        if o.type == 'MESH' and any(m.type == 'ARMATURE' and m.object == armature for m in o.modifiers):
            evaluated = o.evaluated_get(depsgraph)
            points += [tuple(evaluated.matrix_world @ v.co) for v in evaluated.data.vertices]
    points = numpy.array(points)
    return float(numpy.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def evaluated_heads(armature, frame):
    bpy.context.scene.frame_set(frame)
    evaluated = armature.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return {b.name: numpy.array(evaluated.matrix_world @ b.head) for b in evaluated.pose.bones}


def evaluated_turns(armature, frame):
    """Bone name → how the evaluated pose turns the bone from its rest, in world space (3×3)."""
    bpy.context.scene.frame_set(frame)
    evaluated = armature.evaluated_get(bpy.context.evaluated_depsgraph_get())
    world = numpy.array(evaluated.matrix_world)
    turns = {}
    for b in evaluated.pose.bones:
        posed = world @ numpy.array(b.matrix)
        rest = world @ numpy.array(b.bone.matrix_local)
        turns[b.name] = (posed @ numpy.linalg.inv(rest))[:3, :3]
    return turns


def configure(address, token=""):
    prefs = bpy.context.preferences.addons[ADDON].preferences
    prefs.address = address
    prefs.token = token
    prefs.use_tls = False
    wm = bpy.context.window_manager.articulate3d_status
    wm.error = wm.message = ""


def progress_keys(progress):
    return [(p.stage, p.phase, p.step, p.total, p.elapsed_s) for p in progress]


class Recorder:
    """A progress listener: everything the add-on reported, in order."""

    def __init__(self, on_first=None):
        self.seen = []
        self.on_first = on_first

    def __call__(self, progress):
        self.seen.append(progress)
        if self.on_first and len(self.seen) == 1:
            self.on_first(progress)

    def __enter__(self):
        addon.jobs.progress_listeners.append(self)
        return self

    def __exit__(self, *exc):
        addon.jobs.progress_listeners.remove(self)

    def stages(self):
        out = []
        for p in self.seen:
            if not out or out[-1] != p.stage:
                out.append(p.stage)
        return out


class AddonTestCase(unittest.TestCase):
    server_args = ()

    @classmethod
    def setUpClass(cls):
        cls.server = Server(*cls.server_args)

    @classmethod
    def tearDownClass(cls):
        cls.server.stop()

    def setUp(self):
        configure(self.server.address)

    def logged_progress(self, job_id):
        """The job's progress events as the server's log has them (WatchJob from the start)."""
        with Client(self.server.address) as client:
            events = client.watch(job_id).events()
            return progress_keys([client_progress(e) for e in events if e.HasField("progress")])

    def result_of(self, job_id):
        with Client(self.server.address) as client:
            return client.get_result(job_id).articulate

    def assert_keys_match(self, armature, rest, posed_glbs, first_frame, step):
        """The action Blender evaluates puts every joint where the server's pose puts it, and
        turns it as the server's pose turns it from `rest` (the GLB that was sent), so a bone
        whose position is right but whose axes are wrong (a leaf, or one keyed on location to
        compensate) fails too."""
        diagonal = world_diagonal(armature)
        tolerance = 1e-4 * diagonal
        rest_worlds = joint_worlds_blender(rest)
        for index, data in enumerate(posed_glbs):
            reference = joint_positions_blender(data)
            posed_worlds = joint_worlds_blender(data)
            turns = evaluated_turns(armature, first_frame + index * step)
            worst_turn = max(numpy.abs(turns[n] - (posed_worlds[n] @ numpy.linalg.inv(rest_worlds[n]))[:3, :3]).max()
                             for n in reference)
            self.assertLess(worst_turn, 1e-4, f"pose {index}: a bone's rotation is off by {worst_turn:.2e}")
            heads = evaluated_heads(armature, first_frame + index * step)
            self.assertEqual(sorted(n for n in reference if n not in heads), [], "joints without a bone")
            errors = [numpy.linalg.norm(heads[n] - reference[n]) for n in reference]
            worst = max(errors)
            self.assertLess(worst, tolerance, f"pose {index}: worst joint off by {worst / diagonal:.2e} "
                                              f"of the diagonal ({diagonal:.3f})")
            print(f"pose {index}: {len(errors)} joints, worst {worst / diagonal:.2e} of the diagonal, "
                  f"worst rotation entry {worst_turn:.2e}")

    def run_clip(self, asset, clip, time_s, setup=None):
        armature = load_rig(asset)
        if setup:
            setup(armature)
        settings = bpy.context.scene.articulate3d
        settings.mode = 'CLIP'
        settings.clip = clip
        settings.clip_time = time_s
        settings.views = 4
        settings.size = 128
        settings.keypoint_method = 'classical'
        bpy.context.scene.frame_set(1)
        previous = armature.animation_data.action if armature.animation_data else None
        rest_heads = evaluated_heads(armature, 1)
        sent = rest_glb(armature)
        with Recorder() as recorder:
            self.assertEqual(bpy.ops.articulate3d.articulate(), {'FINISHED'})
        status = bpy.context.window_manager.articulate3d_status
        self.assertEqual(status.error, "")
        self.assertIn("keyed 1 pose", status.message)
        self.assertGreater(status.uploaded_bytes, 0)
        # Progress reached the script in the server's order, each stage's steps in order.
        self.assertEqual(recorder.stages(), ["render", "keypoints", "solve", "refine", "save"])
        job_id = recorder.seen[0].job_id
        self.assertTrue(job_id.startswith("blender-"))
        self.assertEqual(progress_keys(recorder.seen), self.logged_progress(job_id))
        # A new action on the artist's own armature (no second rig was imported).
        action = armature.animation_data.action
        self.assertIsNotNone(action)
        self.assertIsNot(action, previous)
        self.assertEqual([o.name for o in bpy.data.objects if o.type == 'ARMATURE'], [armature.name])
        rotation_curves = [c for c in action.fcurves if "rotation" in c.data_path]
        self.assertGreater(len(rotation_curves), 0)
        self.assertTrue(all(len(c.keyframe_points) == 1 for c in rotation_curves))
        posed = self.result_of(job_id).posed_glb
        self.assert_keys_match(armature, sent, [posed], 1, settings.frame_step)
        # The pose is not the rest pose: the comparison above could fail.
        reference = joint_positions_blender(posed)
        moved = max(numpy.linalg.norm(reference[n] - rest_heads[n]) for n in reference if n in rest_heads)
        self.assertGreater(moved, 100 * 1e-4 * world_diagonal(armature))
        # Discarding gives the armature its previous action back.
        self.assertEqual(bpy.ops.articulate3d.discard_action(), {'FINISHED'})
        self.assertIs(armature.animation_data.action, previous)
        self.assertNotIn(action, list(bpy.data.actions))


class ClipMode(AddonTestCase):
    def test_numpy_alias_is_restored_for_the_importer(self):
        self.assertIs(numpy.bool, bool)

    def test_fox(self):
        self.run_clip(FOX, "Walk", 0.4)

    def test_quaternius_sheep(self):
        def inherit_less(armature):
            # Bones that do not inherit their parent's rotation or scale: the conversion to local
            # transforms must honour that (Blender's Bone.convert_local_to_pose does).
            armature.data.bones["Head"].use_inherit_rotation = False
            armature.data.bones["Tail"].inherit_scale = 'NONE'
        self.run_clip(SHEEP, SHEEP_WALK, 0.5, inherit_less)

    def test_cancel_ends_the_job_cancelled(self):
        armature = load_rig(FOX)
        settings = bpy.context.scene.articulate3d
        settings.mode = 'CLIP'
        settings.clip = "Run"
        settings.clip_time = 0.3
        settings.views = 8
        settings.size = 256
        settings.keypoint_method = 'classical'
        previous = armature.animation_data.action
        with Recorder(on_first=lambda p: bpy.ops.articulate3d.cancel()) as recorder:
            self.assertEqual(bpy.ops.articulate3d.articulate(), {'CANCELLED'})
        status = bpy.context.window_manager.articulate3d_status
        self.assertEqual(status.message, "cancelled")
        self.assertEqual(status.error, "")
        self.assertIs(armature.animation_data.action, previous)
        self.assertEqual(settings.job_id, "")  # nothing left to re-attach to
        with Client(self.server.address) as client:
            self.assertEqual(client.get_job(recorder.seen[0].job_id).state, pb.JOB_STATE_CANCELLED)

    def test_reattach_follows_the_job_from_its_last_event(self):
        """A job started, then its session dropped (Blender closed): the scene's record re-attaches."""
        armature = load_rig(FOX)
        settings = bpy.context.scene.articulate3d
        settings.mode = 'CLIP'
        settings.clip = "Walk"
        settings.clip_time = 0.4
        settings.views = 4
        settings.size = 128
        settings.keypoint_method = 'classical'
        with Recorder() as first:
            job = addon.jobs.start(bpy.context)
            while not first.seen:
                self.assertFalse(addon.jobs.pump(bpy.context, timeout_s=0.1))
        self.assertGreater(settings.job_sequence, 0)
        job.session.close()
        addon.jobs._active = None  # as after a restart: only the scene's record is left
        with Recorder() as second:
            self.assertEqual(bpy.ops.articulate3d.reattach(), {'FINISHED'})
        # No progress event lost or repeated across the two sessions.
        self.assertEqual(progress_keys(first.seen + second.seen), self.logged_progress(job.session.job_id))
        self.assertGreater(len(second.seen), 0)
        posed = self.result_of(job.session.job_id).posed_glb
        self.assert_keys_match(armature, rest_glb(armature), [posed], 1, settings.frame_step)


def write_png(path, view):
    """A RenderedView's RGBA8 colour (row 0 on top) as a PNG, through Blender's image writer."""
    color = view.color
    rgba = numpy.frombuffer(color.data, dtype=numpy.uint8).reshape(color.height, color.width, 4)
    image = bpy.data.images.new(os.path.basename(path), color.width, color.height, alpha=True)
    image.pixels = (rgba[::-1].astype(numpy.float32) / 255.0).ravel()
    image.filepath_raw = path
    image.file_format = 'PNG'
    image.save()
    bpy.data.images.remove(image)


class ImageMode(AddonTestCase):
    def test_target_views_from_a_folder(self):
        """The targets are the server's own renders of the rig at rest, saved as PNG files: the
        mechanics of the mode (files → request → keys), not a pose worth looking at."""
        folder = tempfile.mkdtemp(prefix="a3d-targets-")
        try:
            request = pb.RenderRequest(views=pb.ViewSet(views=4, size=128))
            with open(shared(FOX), "rb") as f:
                request.asset.data = f.read()
            with Client(self.server.address) as client:
                views = client.submit(request).wait().render.views
            for view in views:
                write_png(os.path.join(folder, f"view_{view.index}.png"), view)
            armature = load_rig(FOX)
            settings = bpy.context.scene.articulate3d
            settings.mode = 'IMAGES'
            settings.images_dir = folder
            settings.views = settings.size = 0  # taken from the files
            settings.keypoint_method = 'classical'
            status = bpy.context.window_manager.articulate3d_status
            with Recorder() as recorder:
                self.assertEqual(bpy.ops.articulate3d.articulate(), {'FINISHED'})
            self.assertGreater(status.uploaded_bytes, 0)
            self.assertEqual(recorder.stages(), ["render", "keypoints", "solve", "refine", "save"])
            result = self.result_of(recorder.seen[0].job_id)
            self.assertEqual(len(result.target_views), 4)
            self.assert_keys_match(armature, rest_glb(armature), [result.posed_glb],
                                   bpy.context.scene.frame_current, settings.frame_step)
            # With "also import", the server's GLB comes in beside the rig, on its +X side.
            settings.import_result = True
            before = set(bpy.data.objects)
            self.assertEqual(bpy.ops.articulate3d.articulate(), {'FINISHED'})
            # The same rig again: the server has its GLB, so nothing is uploaded a second time.
            self.assertEqual(status.uploaded_bytes, 0)
            added = [o for o in bpy.data.objects if o not in before]
            imported = [o for o in added if o.type == 'ARMATURE']
            self.assertEqual(len(imported), 1)
            self.assertGreater(imported[0].matrix_world.translation.x,
                               armature.matrix_world.translation.x + 0.5 * armature.dimensions.x)
            settings.import_result = False
            # A folder without PNG files is the UI's error.
            for name in os.listdir(folder):
                os.unlink(os.path.join(folder, name))
            with self.assertRaises(RuntimeError) as caught:
                bpy.ops.articulate3d.articulate()
            self.assertIn("has no PNG file", str(caught.exception))
        finally:
            shutil.rmtree(folder, ignore_errors=True)


class Preview(unittest.TestCase):
    """A Progress.preview (RGB8, row 0 on top) becomes the panel's icon, rows flipped to
    Blender's bottom-up order. (Generate sends previews; Articulate does not yet.)"""

    def test_preview_strip_becomes_the_panel_icon(self):
        pixels = bytes([10, 20, 30, 40, 50, 60, 70, 80, 90,        # top row: 3 pixels
                        200, 210, 220, 230, 240, 250, 0, 5, 15])   # bottom row
        image = pb.Image(width=3, height=2, channels=3, format=pb.Image.FORMAT_U8, data=pixels)
        status = bpy.context.window_manager.articulate3d_status
        addon.jobs._show_preview(status, image)
        self.assertEqual(status.preview, addon.jobs.PREVIEW_KEY)  # (icon ids exist only with a UI)
        preview = addon.jobs._previews[addon.jobs.PREVIEW_KEY]
        self.assertEqual(tuple(preview.image_size), (3, 2))
        got = numpy.array(preview.image_pixels_float[:]).reshape(2, 3, 4)
        self.assertTrue(numpy.allclose(got[0, 0], (200 / 255, 210 / 255, 220 / 255, 1), atol=1e-6))
        self.assertTrue(numpy.allclose(got[1, 2], (70 / 255, 80 / 255, 90 / 255, 1), atol=1e-6))
        # A malformed preview is ignored, not raised into the modal loop.
        addon.jobs._show_preview(status, pb.Image(width=3, height=2, channels=3,
                                                  format=pb.Image.FORMAT_U8, data=b"short"))
        self.assertEqual(tuple(preview.image_size), (3, 2))


class Environment(unittest.TestCase):
    def test_default_packages_folder_is_where_the_system_grpc_lives(self):
        """With the preference empty, the add-on would add the folders of the system interpreter
        of Blender's Python version; grpc (python3-grpcio) must be in one of them."""
        import grpc
        folders = addon.environment._interpreter_site_packages()
        self.assertIn(os.path.dirname(os.path.dirname(os.path.abspath(grpc.__file__))), folders)


class ConnectionLoss(unittest.TestCase):
    def test_a_dropped_server_leaves_the_job_to_re_attach(self):
        server = Server()
        try:
            configure(server.address)
            load_rig(FOX)
            settings = bpy.context.scene.articulate3d
            settings.mode = 'CLIP'
            settings.clip = "Run"
            settings.clip_time = 0.3
            settings.views = 8
            settings.size = 256
            settings.keypoint_method = 'classical'
            with Recorder(on_first=lambda p: server.process.kill()):
                with self.assertRaises(RuntimeError) as caught:
                    bpy.ops.articulate3d.articulate()
            self.assertIn(f"cannot reach the server at {server.address}", str(caught.exception))
            self.assertNotIn("Traceback", str(caught.exception))
            self.assertTrue(settings.job_id.startswith("blender-"))  # the panel offers Re-attach
            self.assertGreater(settings.job_sequence, 0)
            self.assertTrue(bpy.ops.articulate3d.reattach.poll())
            bpy.ops.articulate3d.forget()
            self.assertEqual(settings.job_id, "")
        finally:
            server.process.wait()
            server.stop()


class Tls(unittest.TestCase):
    """TLS with the CA file named in the preferences (a throwaway CA, as the server's own TLS
    test makes one; the server's certificate names 127.0.0.1)."""

    def test_check_server_over_tls(self):
        d = tempfile.mkdtemp(prefix="a3d-blender-tls-")
        try:
            with open(os.path.join(d, "san.cnf"), "w") as f:
                f.write("subjectAltName=IP:127.0.0.1\n")
            for command in (
                    f"openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=a3d-test-ca -keyout {d}/ca.key -out {d}/ca.pem",
                    f"openssl req -newkey rsa:2048 -nodes -subj /CN=127.0.0.1 -keyout {d}/server.key -out {d}/server.csr",
                    f"openssl x509 -req -in {d}/server.csr -CA {d}/ca.pem -CAkey {d}/ca.key -CAcreateserial -days 1 "
                    f"-extfile {d}/san.cnf -out {d}/server.pem"):
                subprocess.run(command.split(), check=True, capture_output=True)
            server = Server("--tls-cert-file", f"{d}/server.pem", "--tls-key-file", f"{d}/server.key")
            try:
                configure(server.address)
                prefs = bpy.context.preferences.addons[ADDON].preferences
                prefs.use_tls = True
                prefs.ca_file = f"{d}/ca.pem"
                self.assertEqual(bpy.ops.articulate3d.check_server(), {'FINISHED'})
                self.assertIn("articulate3d-server", bpy.context.window_manager.articulate3d_status.server)
                prefs.ca_file = f"{d}/no-such-ca.pem"
                with self.assertRaises(RuntimeError) as caught:
                    bpy.ops.articulate3d.check_server()
                self.assertIn("cannot read the CA file", str(caught.exception))
                prefs.use_tls = False  # plaintext to a TLS server: refused, with the reason
                with self.assertRaises(RuntimeError) as caught:
                    bpy.ops.articulate3d.check_server()
                self.assertNotIn("Traceback", str(caught.exception))
                self.assertIn(server.address, str(caught.exception))
            finally:
                server.stop()
                configure("127.0.0.1:1")
        finally:
            shutil.rmtree(d, ignore_errors=True)


class Errors(AddonTestCase):
    server_args = ("--auth-tokens", "blender-right-token=run", "--max-asset-bytes", "4096")

    def setUp(self):
        configure(self.server.address, "blender-right-token")

    def assert_ui_error(self, operator, expected):
        with self.assertRaises(RuntimeError) as caught:
            operator()
        message = str(caught.exception)
        self.assertNotIn("Traceback", message)
        self.assertIn(expected, message)
        self.assertIn(expected, bpy.context.window_manager.articulate3d_status.error)

    def clip_settings(self):
        settings = bpy.context.scene.articulate3d
        settings.mode = 'CLIP'
        settings.clip = "Walk"
        settings.clip_time = 0.4

    def test_wrong_token(self):
        load_rig(FOX)
        self.clip_settings()
        configure(self.server.address, "not-the-token")
        self.assert_ui_error(bpy.ops.articulate3d.check_server, "the server refused the token")
        self.assert_ui_error(bpy.ops.articulate3d.articulate, "the server refused the token")

    def test_asset_too_large(self):
        load_rig(FOX)
        self.clip_settings()
        self.assert_ui_error(bpy.ops.articulate3d.articulate, "the server refused the rig's GLB")
        self.assertIn("over the limit of 4096 bytes", bpy.context.window_manager.articulate3d_status.error)

    def test_no_armature_selected(self):
        armature = load_rig(FOX)
        select(next(o for o in bpy.data.objects if o.type == 'MESH'))
        self.assert_ui_error(bpy.ops.articulate3d.articulate, "no armature selected")
        self.assertIsNotNone(armature)

    def test_mesh_skinned_to_another_armature(self):
        armature = load_rig(FOX)
        other = bpy.data.objects.new("OtherRig", armature.data.copy())
        bpy.context.scene.collection.objects.link(other)
        mesh = next(o for o in bpy.data.objects if o.type == 'MESH')
        next(m for m in mesh.modifiers if m.type == 'ARMATURE').object = other
        select(armature, mesh)
        self.assert_ui_error(bpy.ops.articulate3d.articulate,
                             f"mesh '{mesh.name}' is skinned to armature 'OtherRig', not to '{armature.name}'")

    def test_server_unreachable(self):
        load_rig(FOX)
        self.clip_settings()
        configure("127.0.0.1:1", "blender-right-token")
        self.assert_ui_error(bpy.ops.articulate3d.check_server, "cannot reach the server at 127.0.0.1:1")
        self.assert_ui_error(bpy.ops.articulate3d.articulate, "cannot reach the server at 127.0.0.1:1")


class TextMode(AddonTestCase):
    """The seeded random tiny model: the poses mean nothing; the mechanics are what is checked."""

    @classmethod
    def setUpClass(cls):
        cls.server_args = ("--model-dir", os.path.join(SHARED_DIR, "goldens", "tiny"),
                           "--model-precision", "f32")
        super().setUpClass()

    def test_two_prompts_give_two_keyframes(self):
        self.assertEqual(bpy.ops.articulate3d.check_server(), {'FINISHED'})
        server = bpy.context.window_manager.articulate3d_status.server
        serving = next(line for line in server.splitlines() if line.startswith("serving: "))
        self.assertIn("articulate", serving.split(": ")[1].split(", "))
        self.assertIn("model mvdream: f32", server)

        armature = load_rig(FOX)
        settings = bpy.context.scene.articulate3d
        settings.mode = 'TEXT'
        for text in ("a fox sitting", "a fox lying down"):
            settings.prompts.add().text = text
        settings.source_prompt = "a fox standing"
        settings.views = 2
        settings.size = 0
        settings.steps = 3
        settings.preview_every = 1
        settings.keypoint_method = 'features'
        settings.frame_step = 7
        bpy.context.scene.frame_set(5)
        with Recorder() as recorder:
            self.assertEqual(bpy.ops.articulate3d.articulate(), {'FINISHED'})
        status = bpy.context.window_manager.articulate3d_status
        self.assertIn("keyed 2 poses", status.message)
        stages = set(recorder.stages())
        for stage in ("inversion", "articulation", "keypoints", "solve", "save"):
            self.assertIn(stage, stages)
        action = armature.animation_data.action
        for curve in action.fcurves:
            if "rotation" in curve.data_path:
                self.assertEqual([k.co[0] for k in curve.keyframe_points], [5.0, 12.0])
        result = self.result_of(recorder.seen[0].job_id)
        self.assertEqual(len(result.more), 1)
        self.assert_keys_match(armature, rest_glb(armature), [result.posed_glb, result.more[0].posed_glb], 5, 7)


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    outcome = unittest.main(argv=["test_addon", "-v", *argv], exit=False).result
    if not outcome.wasSuccessful():
        raise SystemExit(1)
