"""One sentence for the artist per failure, with the server's own message where there is one."""

from __future__ import annotations

from . import environment
from .environment import EnvironmentProblem
from .glb import GlbError
from .rig import RigError


def describe(error: BaseException, address: str = "") -> str:
    if isinstance(error, (RigError, EnvironmentProblem, GlbError)):
        return str(error)
    try:
        client = environment.client_module()
        grpc = environment.grpc_module()
    except ImportError:
        return f"{type(error).__name__}: {error}"
    if not isinstance(error, client.ServerError):
        return f"{type(error).__name__}: {error}"
    code, details = error.code, error.details
    codes = grpc.StatusCode
    if code == codes.UNAUTHENTICATED:
        return f"the server refused the token ({details}); set the token in the add-on preferences"
    if code == codes.PERMISSION_DENIED:
        return f"the token may not do this ({details})"
    if code == codes.UNAVAILABLE and ("connect" in details.lower() or "dns" in details.lower()
                                      or "unreachable" in details.lower()):
        return f"cannot reach the server at {address}: {details}"
    if code == codes.DEADLINE_EXCEEDED:
        return f"the server at {address} did not answer in time ({details})"
    if code == codes.RESOURCE_EXHAUSTED:
        hint = f" (retry in {error.retry_after_s:.0f} s)" if error.retry_after_s else ""
        return f"the server is out of room: {details}{hint}"
    if code == codes.CANCELLED:
        return f"the job was cancelled ({details})"
    words = code.name.replace("_", " ").lower()
    upload = getattr(error, "during_upload", None)
    if upload is not None:
        return f"the server refused the rig's GLB ({upload / 1024:.0f} KiB, {words}): {details}"
    return f"the server refused the job ({words}): {details}"


def is_cancelled(error: BaseException) -> bool:
    try:
        client = environment.client_module()
        grpc = environment.grpc_module()
    except ImportError:
        return False
    return isinstance(error, client.ServerError) and error.code == grpc.StatusCode.CANCELLED
