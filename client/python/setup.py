"""Generates the gRPC stubs of proto/articulate3d/v1/articulate3d.proto into the package while it is
built, with grpc_tools' protoc (the Python that builds the package is the one whose protobuf
runtime the stubs are made for). The .proto files are found in A3D_PROTO_DIR, or in ../../proto
relative to this file (a checkout)."""
import os
import sys

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))
PROTO = "articulate3d/v1/articulate3d.proto"


class BuildWithStubs(build_py):
    def run(self):
        proto_dir = os.environ.get("A3D_PROTO_DIR") or os.path.join(HERE, "..", "..", "proto")
        if not os.path.isfile(os.path.join(proto_dir, PROTO)):
            sys.exit(f"articulate3d-client: {PROTO} not found under {proto_dir} (set A3D_PROTO_DIR)")
        from grpc_tools import protoc  # a build requirement (pyproject.toml)
        out = self.build_lib
        os.makedirs(os.path.join(out, "articulate3d", "v1"), exist_ok=True)
        code = protoc.main(["protoc", f"-I{proto_dir}", f"--python_out={out}", f"--grpc_python_out={out}",
                            os.path.join(proto_dir, PROTO)])
        if code != 0:
            sys.exit(f"articulate3d-client: protoc failed on {PROTO} ({code})")
        # The generated modules import each other as articulate3d.v1.*: make those packages.
        for package in ("articulate3d", os.path.join("articulate3d", "v1")):
            open(os.path.join(out, package, "__init__.py"), "a").close()
        super().run()


setup(cmdclass={"build_py": BuildWithStubs})
