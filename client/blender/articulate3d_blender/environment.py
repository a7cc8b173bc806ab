"""What the add-on needs from Blender's Python before it can talk to the server or import a GLB.

Two things are not a given inside Blender:
- `import grpc`: grpcio is a compiled package (Debian's python3-grpcio). Blender's own Python may
  not see the folder it is installed in (a Blender build with a bundled Python, or a sys.path
  without the system's dist-packages). The add-on then adds a site-packages folder: the one the
  artist names in the preferences, or, by default, the folders of the system interpreter of the
  same Python version (a compiled package only loads into the version it was built for).
- Blender 3.4's glTF importer still uses `numpy.bool`, which numpy 1.24 (Debian 12) removed; the
  importer fails with an AttributeError unless the old alias (the builtin bool) is put back first.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import subprocess
import sys
from typing import List

_HERE = os.path.dirname(os.path.abspath(__file__))
# The generated stubs and the articulate3d_client package travel inside the add-on zip.
VENDOR_DIR = os.path.join(_HERE, "vendor")


class EnvironmentProblem(Exception):
    """grpc (or the bundled client) cannot be imported; the message says what to set."""


def restore_numpy_bool_alias() -> None:
    """Puts back numpy.bool (= bool) where numpy removed it, so Blender 3.4's glTF importer runs.
    The alias is what numpy itself defined before 1.24, so nothing else changes meaning."""
    try:
        import numpy
    except ImportError:  # no numpy, no importer that needs it
        return
    if "bool" not in numpy.__dict__:
        numpy.bool = bool


def _interpreter_site_packages() -> List[str]:
    """The site-packages folders of a system interpreter of Blender's own Python version: the
    distribution's (/usr/bin) first, then the one on PATH; of those, the first whose folders hold
    grpc (a pyenv or venv interpreter of the same version often does not)."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    candidates = []
    for interpreter in (f"/usr/bin/python{version}", shutil.which(f"python{version}")):
        if interpreter and os.path.exists(interpreter) and interpreter not in candidates:
            candidates.append(interpreter)
    found: List[List[str]] = []
    for interpreter in candidates:
        script = ("import json, site, sys; "
                  "print(json.dumps([list(sys.version_info[:2]), site.getsitepackages()]))")
        try:
            out = subprocess.run([interpreter, "-c", script], capture_output=True, text=True,
                                 timeout=10, check=True).stdout
            found_version, folders = json.loads(out)
        except (OSError, ValueError, subprocess.SubprocessError):
            continue
        if tuple(found_version) == sys.version_info[:2]:
            found.append([f for f in folders if os.path.isdir(f)])
    for folders in found:
        if any(os.path.isdir(os.path.join(f, "grpc")) for f in folders):
            return folders
    return found[0] if found else []


def _add(folder: str) -> None:
    if folder not in sys.path:
        sys.path.append(folder)  # appended: Blender's own modules keep precedence


def prepare(site_packages: str = "") -> None:
    """Makes grpc and the bundled client importable. `site_packages` is the preference ("" means
    the system interpreter's folders when its Python version matches Blender's). Raises
    EnvironmentProblem with what to do when grpc still cannot be imported."""
    if VENDOR_DIR not in sys.path:
        sys.path.insert(0, VENDOR_DIR)
    tried: List[str] = []
    try:
        importlib.import_module("grpc")
        return
    except ImportError:
        pass
    folders = [site_packages] if site_packages else _interpreter_site_packages()
    for folder in folders:
        if not os.path.isdir(folder):
            raise EnvironmentProblem(f"the Python packages folder '{folder}' (add-on preferences) "
                                     "does not exist")
        tried.append(folder)
        _add(folder)
    try:
        importlib.import_module("grpc")
    except ImportError as error:
        where = ", ".join(tried) if tried else "no folder (no system python" \
            f"{sys.version_info.major}.{sys.version_info.minor} found)"
        raise EnvironmentProblem(
            f"cannot import grpc in Blender's Python {sys.version.split()[0]} ({error}); looked in "
            f"{where}. Install grpcio and protobuf for this Python version (Debian: python3-grpcio "
            "python3-protobuf) and name their site-packages folder in the add-on preferences"
        ) from None


def client_module():
    """The articulate3d_client package (imported lazily so the add-on registers without grpc)."""
    import articulate3d_client
    return articulate3d_client


def pb_module():
    from articulate3d.v1 import articulate3d_pb2
    return articulate3d_pb2


def grpc_module():
    import grpc
    return grpc
