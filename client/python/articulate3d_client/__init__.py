"""A small, typed client of articulate3d-server for asset pipelines and DCC tools.

    from articulate3d_client import Client
    with Client("127.0.0.1:50051", token="...") as client:
        result = client.pose("fox.glb", "a fox sitting", on_progress=print)
        open("fox_sitting.glb", "wb").write(result.posed_glb)

The generated stubs (articulate3d/v1/*_pb2*.py) are built by CMake into <build>/python; put that
directory and client/python on PYTHONPATH.
"""

from .client import (Client, JobFailed, JobHandle, Progress, ServerError, JobState, progress_of)

__all__ = ["Client", "JobFailed", "JobHandle", "Progress", "ServerError", "JobState", "progress_of"]
