"""The Python client as a user installs it: a wheel built from client/python alone (pip, no build
tree) carries the generated stubs, imports without PYTHONPATH tricks, and its PNG writer makes
files any decoder reads. Run by CTest with the system python3 (python3-grpcio, python3-grpc-tools,
python3-setuptools)."""
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import unittest
import zipfile
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.join(HERE, "..", "..")


class PythonPackage(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix="a3d-wheel-")
        # A copy of client/python alone, the proto found through A3D_PROTO_DIR: the package must
        # not rely on the checkout around it, and the source tree stays clean.
        package = os.path.join(cls.tmp, "src")
        shutil.copytree(os.path.join(SOURCE, "client", "python"), package,
                        ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
        env = dict(os.environ, A3D_PROTO_DIR=os.path.join(SOURCE, "proto"))
        wheels = os.path.join(cls.tmp, "wheels")
        subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-build-isolation", "--no-deps",
                        "--no-index", "-w", wheels, package], check=True, env=env,
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        [wheel] = [f for f in os.listdir(wheels) if f.endswith(".whl")]
        cls.site = os.path.join(cls.tmp, "site")
        with zipfile.ZipFile(os.path.join(wheels, wheel)) as z:
            cls.names = z.namelist()
            z.extractall(cls.site)

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_wheel_carries_the_stubs_and_imports_on_its_own(self):
        for name in ("articulate3d_client/client.py", "articulate3d/v1/articulate3d_pb2.py",
                     "articulate3d/v1/articulate3d_pb2_grpc.py"):
            self.assertIn(name, self.names)
        code = ("import articulate3d_client, articulate3d.v1.articulate3d_pb2 as pb; "
                "assert articulate3d_client.__file__.startswith(%r); "
                "print(pb.ArticulateRequest(preview_every=2).preview_every)" % self.site)
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        env["PYTHONPATH"] = self.site
        out = subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=self.tmp,
                             stdout=subprocess.PIPE).stdout
        self.assertEqual(out.strip(), b"2")

    def test_previews_are_saved_as_png(self):
        sys.path.insert(0, self.site)
        try:
            from articulate3d.v1 import articulate3d_pb2 as pb
            from articulate3d_client import save_preview
        finally:
            sys.path.pop(0)
        image = pb.Image(width=2, height=1, channels=3, format=pb.Image.FORMAT_U8, data=bytes([255, 0, 0, 0, 0, 255]))
        event = pb.JobEvent(job_id="j", sequence=3)
        event.progress.stage = "rsactrl"
        event.progress.step = 7
        event.progress.preview.CopyFrom(image)
        path = save_preview(event, os.path.join(self.tmp, "previews"))
        self.assertEqual(os.path.basename(path), "rsactrl_step_007.png")
        data = open(path, "rb").read()
        self.assertEqual(data[:8], b"\x89PNG\r\n\x1a\n")
        # Decode by hand: IHDR says 2x1 RGB, IDAT inflates to the filter byte and the pixels.
        width, height, depth, color = struct.unpack(">IIBB", data[16:26])
        self.assertEqual((width, height, depth, color), (2, 1, 8, 2))
        idat = data.index(b"IDAT")
        length = struct.unpack(">I", data[idat - 4:idat])[0]
        self.assertEqual(zlib.decompress(data[idat + 4:idat + 4 + length]), b"\x00" + image.data)
        self.assertIsNone(save_preview(pb.JobEvent(job_id="j"), self.tmp))


if __name__ == "__main__":
    unittest.main()
