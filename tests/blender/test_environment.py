"""The add-on on a Blender whose sys.path does not reach the system's grpc (as with a Blender
that bundles its own Python): the folders holding compiled packages are taken off sys.path before
anything imports grpc, and the add-on must find them again from its preference or by default.

    blender -b --factory-startup --python-exit-code 1 --python test_environment.py

Environment as for test_addon.py (A3D_ADDON_ZIP, BLENDER_USER_SCRIPTS, BLENDER_USER_CONFIG)."""

import os
import sys
import tempfile
import unittest

import bpy
import numpy  # noqa: F401  (a Blender that bundles Python bundles numpy too: keep it loaded)

STRIPPED = [p for p in sys.path if p.endswith(("dist-packages", "site-packages"))]
sys.path[:] = [p for p in sys.path if p not in STRIPPED]

bpy.ops.preferences.addon_install(filepath=os.environ["A3D_ADDON_ZIP"], overwrite=True)
bpy.ops.preferences.addon_enable(module="articulate3d_blender")
from articulate3d_blender import environment  # noqa: E402


class WithoutTheSystemPackages(unittest.TestCase):
    def test_1_grpc_is_out_of_reach(self):
        self.assertTrue(STRIPPED)
        with self.assertRaises(ImportError):
            import grpc  # noqa: F401

    def test_2_a_missing_preference_folder_is_named(self):
        missing = os.path.join(tempfile.gettempdir(), "a3d-no-such-site-packages")
        with self.assertRaises(environment.EnvironmentProblem) as caught:
            environment.prepare(missing)
        self.assertIn(f"'{missing}' (add-on preferences) does not exist", str(caught.exception))

    def test_3_a_folder_without_grpc_says_what_to_install(self):
        empty = tempfile.mkdtemp(prefix="a3d-empty-site-")
        with self.assertRaises(environment.EnvironmentProblem) as caught:
            environment.prepare(empty)
        message = str(caught.exception)
        self.assertIn("cannot import grpc", message)
        self.assertIn(empty, message)
        self.assertIn("python3-grpcio", message)

    def test_4_the_default_finds_the_system_folders(self):
        environment.prepare("")
        import grpc  # noqa: F401
        client = environment.client_module()
        self.assertTrue(hasattr(client, "Client"))


if __name__ == "__main__":
    outcome = unittest.main(argv=["test_environment", "-v"], exit=False).result
    if not outcome.wasSuccessful():
        raise SystemExit(1)
