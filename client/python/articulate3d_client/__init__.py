"""A small, typed client of articulate3d-server for asset pipelines and DCC tools.

    from articulate3d_client import Client
    with Client("127.0.0.1:50051", token="...") as client:
        result = client.pose("fox.glb", "a fox sitting", on_progress=print)
        open("fox_sitting.glb", "wb").write(result.posed_glb)

Install it with `pip install client/python` (the gRPC stubs are generated while the package is
built); in a build tree, <build>/python holds the same stubs for PYTHONPATH use.
"""

from .client import (Client, JobFailed, JobHandle, Progress, ServerError, JobState, png_bytes,
                     progress_of, save_preview)

__all__ = ["Client", "JobFailed", "JobHandle", "Progress", "ServerError", "JobState", "png_bytes",
           "progress_of", "save_preview"]
