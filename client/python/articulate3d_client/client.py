"""The Articulate3D Python client: jobs as handles you can watch, resume, cancel and collect."""

from __future__ import annotations

import hashlib
import os
import struct
import time
import zlib
from dataclasses import dataclass, field
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Union

import grpc

from articulate3d.v1 import articulate3d_pb2 as pb
from articulate3d.v1 import articulate3d_pb2_grpc as rpc

MAX_MESSAGE_BYTES = 256 << 20
UPLOAD_CHUNK_BYTES = 1 << 20


class JobState:
    QUEUED = pb.JOB_STATE_QUEUED
    RUNNING = pb.JOB_STATE_RUNNING
    SUCCEEDED = pb.JOB_STATE_SUCCEEDED
    FAILED = pb.JOB_STATE_FAILED
    CANCELLED = pb.JOB_STATE_CANCELLED
    INTERRUPTED = pb.JOB_STATE_INTERRUPTED
    TERMINAL = (SUCCEEDED, FAILED, CANCELLED, INTERRUPTED)


class ServerError(Exception):
    """An RPC failed: `code` is the grpc.StatusCode, `retry_after_s` the server's hint (queue full)."""

    def __init__(self, error: grpc.RpcError):
        self.code: grpc.StatusCode = error.code()
        self.details: str = error.details() or ""
        self.retry_after_s: Optional[float] = None
        for key, value in (error.trailing_metadata() or ()):
            if key == "a3d-retry-after-s":
                self.retry_after_s = float(value)
        super().__init__(f"{self.code.name}: {self.details}")


class JobFailed(ServerError):
    """The job ended failed, cancelled or interrupted; `job_id` names it."""

    def __init__(self, error: grpc.RpcError, job_id: str):
        super().__init__(error)
        self.job_id = job_id


@dataclass(frozen=True)
class Progress:
    job_id: str
    stage: str
    phase: str
    step: int
    total: int
    elapsed_s: float
    eta_s: float  # < 0 when unknown
    message: str
    metrics: Dict[str, float] = field(default_factory=dict)


ProgressCallback = Callable[[Progress], None]


def png_bytes(image: pb.Image) -> bytes:
    """An 8-bit image (1, 3 or 4 channels) or an already encoded PNG as PNG bytes (stdlib only);
    b"" for other formats (float buffers stay in the result)."""
    if image.format == pb.Image.FORMAT_PNG:
        return image.data
    color_type = {1: 0, 3: 2, 4: 6}.get(image.channels)
    row = image.width * image.channels
    if image.format != pb.Image.FORMAT_U8 or color_type is None or len(image.data) != row * image.height:
        return b""
    raw = b"".join(b"\x00" + image.data[y * row:(y + 1) * row] for y in range(image.height))

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    header = struct.pack(">IIBBBBB", image.width, image.height, 8, color_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def save_preview(event: pb.JobEvent, directory: str) -> Optional[str]:
    """Writes a progress event's preview as DIR/STAGE_step_SSS.png, the name the CLI's --out
    uses under previews/; returns the path, or None when the event has no preview."""
    if not event.HasField("progress") or not event.progress.HasField("preview"):
        return None
    p = event.progress
    data = png_bytes(p.preview)
    if not data:
        return None
    os.makedirs(directory, exist_ok=True)
    stage = f"{p.stage}_{p.phase}" if p.phase else p.stage
    path = os.path.join(directory, f"{stage}_step_{p.step:03d}.png")
    with open(path, "wb") as f:
        f.write(data)
    return path


def progress_of(event: pb.JobEvent) -> Progress:
    """The Progress of a JobEvent that has one (event.HasField("progress"))."""
    p = event.progress
    return Progress(event.job_id, p.stage, p.phase, p.step, p.total, p.elapsed_s, p.eta_s,
                    p.message, dict(p.metrics))


class JobHandle:
    """A job on the server. `events()` streams its log (resuming after disconnects), `wait()`
    returns its JobResult or raises JobFailed, `cancel()` stops it."""

    def __init__(self, client: "Client", job_id: str, stream: Optional[Iterator[pb.JobEvent]] = None):
        self._client = client
        self.job_id = job_id
        self._stream = stream
        self.last_sequence = 0
        self.state = pb.JOB_STATE_UNSPECIFIED
        self._result: Optional[pb.JobResult] = None
        self._result_bytes = 0

    def events(self, resume_retries: int = 3) -> Iterator[pb.JobEvent]:
        """Every event after `last_sequence`, in order, until the job ends. A broken stream is
        resumed with WatchJob from the last event seen, so no event is lost or repeated."""
        attempts = 0
        while True:
            stream = self._stream or self._client._stub.WatchJob(
                pb.WatchJobRequest(job_id=self.job_id, after_sequence=self.last_sequence),
                metadata=self._client._metadata)
            self._stream = None
            try:
                for event in stream:
                    if event.sequence <= self.last_sequence:
                        continue
                    self.job_id = event.job_id
                    self.last_sequence = event.sequence
                    if event.HasField("state"):
                        self.state = event.state.state
                        self._result_bytes = event.result_bytes
                        if event.HasField("result"):
                            self._result = event.result
                    yield event
                return
            except grpc.RpcError as error:
                if self.state in JobState.TERMINAL:
                    raise JobFailed(error, self.job_id) from None
                if error.code() == grpc.StatusCode.UNAVAILABLE and attempts < resume_retries and self.job_id:
                    attempts += 1
                    time.sleep(0.2 * attempts)
                    continue
                raise ServerError(error) from None

    def wait(self, on_progress: Optional[ProgressCallback] = None,
             previews_dir: Optional[str] = None) -> pb.JobResult:
        """The job's result once it succeeds. `previews_dir`: every preview the job sends is saved
        there as it arrives (save_preview), as the CLI's --out does."""
        for event in self.events():
            if on_progress and event.HasField("progress"):
                on_progress(progress_of(event))
            if previews_dir:
                save_preview(event, previews_dir)
        return self.result()

    def result(self) -> pb.JobResult:
        """The result of a job whose events() ended SUCCEEDED: the one inlined in its last event,
        or fetched with GetResult when it was too large to inline."""
        if self.state != pb.JOB_STATE_SUCCEEDED:
            raise RuntimeError(f"job {self.job_id} ended in state {pb.JobState.Name(self.state)}")
        if self._result is None:
            self._result = self._client.get_result(self.job_id)
        return self._result

    def cancel(self) -> pb.Job:
        return self._client.cancel(self.job_id)

    def info(self) -> pb.Job:
        return self._client.get_job(self.job_id)


class Client:
    """A connection to articulate3d-server. Message-size limits are set explicitly (meshes and
    8 views exceed gRPC's 4 MB default)."""

    def __init__(self, address: str = "127.0.0.1:50051", token: Optional[str] = None,
                 root_certificates: Optional[bytes] = None,
                 certificate_chain: Optional[bytes] = None, private_key: Optional[bytes] = None,
                 target_name_override: Optional[str] = None, tls: bool = False):
        """TLS is used when `tls` is set or certificates are given; without root_certificates the
        system's roots verify the server."""
        options = [("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
                   ("grpc.max_send_message_length", MAX_MESSAGE_BYTES)]
        if tls or root_certificates is not None or certificate_chain is not None:
            if target_name_override:
                options.append(("grpc.ssl_target_name_override", target_name_override))
            credentials = grpc.ssl_channel_credentials(root_certificates, private_key, certificate_chain)
            self._channel = grpc.secure_channel(address, credentials, options=options)
        else:
            self._channel = grpc.insecure_channel(address, options=options)
        self._stub = rpc.Articulate3DStub(self._channel)
        self._metadata = (("authorization", f"Bearer {token}"),) if token else ()

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _call(self, method, request):
        try:
            return method(request, metadata=self._metadata)
        except grpc.RpcError as error:
            raise ServerError(error) from None

    # -- server --------------------------------------------------------------------------------
    def server_info(self, timeout_s: Optional[float] = None) -> pb.ServerInfo:
        """The server's version, stages and limits; `timeout_s` bounds the wait (UI checks)."""
        try:
            return self._stub.GetServerInfo(pb.GetServerInfoRequest(), metadata=self._metadata,
                                            timeout=timeout_s)
        except grpc.RpcError as error:
            raise ServerError(error) from None

    # -- assets --------------------------------------------------------------------------------
    def upload(self, asset: Union[str, bytes, os.PathLike]) -> str:
        """Uploads a glTF/GLB once and returns its sha256, to reference from many jobs."""
        data = _asset_bytes(asset)
        digest = hashlib.sha256(data).hexdigest()

        def chunks():
            for offset in range(0, max(len(data), 1), UPLOAD_CHUNK_BYTES):
                chunk = pb.UploadAssetChunk(data=data[offset:offset + UPLOAD_CHUNK_BYTES])
                if offset == 0:
                    chunk.total_bytes = len(data)
                    chunk.sha256 = digest
                yield chunk

        return self._call(self._stub.UploadAsset, chunks()).sha256

    # -- jobs ----------------------------------------------------------------------------------
    def submit(self, request: Union[pb.RenderRequest, pb.GenerateRequest, pb.DetectKeypointsRequest,
                                    pb.SolvePoseRequest, pb.ArticulateRequest, pb.DiagnosticRequest]
               ) -> JobHandle:
        """Starts (or, with options.job_id of an existing job, re-attaches to) a job."""
        method = {
            pb.RenderRequest: self._stub.Render,
            pb.GenerateRequest: self._stub.Generate,
            pb.DetectKeypointsRequest: self._stub.DetectKeypoints,
            pb.SolvePoseRequest: self._stub.SolvePose,
            pb.ArticulateRequest: self._stub.Articulate,
            pb.DiagnosticRequest: self._stub.RunDiagnostic,
        }[type(request)]
        stream = method(request, metadata=self._metadata)
        return JobHandle(self, request.options.job_id, stream)

    def watch(self, job_id: str, after_sequence: int = 0) -> JobHandle:
        """A handle that resumes the job's event stream after `after_sequence`."""
        handle = JobHandle(self, job_id)
        handle.last_sequence = after_sequence
        return handle

    def get_job(self, job_id: str) -> pb.Job:
        return self._call(self._stub.GetJob, pb.GetJobRequest(job_id=job_id))

    def cancel(self, job_id: str) -> pb.Job:
        return self._call(self._stub.CancelJob, pb.CancelJobRequest(job_id=job_id))

    def list_jobs(self, states: Optional[List[int]] = None, limit: int = 0) -> List[pb.Job]:
        return list(self._call(self._stub.ListJobs, pb.ListJobsRequest(states=states or [], limit=limit)).jobs)

    def get_result(self, job_id: str) -> pb.JobResult:
        data = bytearray()
        digest = ""
        try:
            for chunk in self._stub.GetResult(pb.GetResultRequest(job_id=job_id), metadata=self._metadata):
                if chunk.offset != len(data):
                    raise RuntimeError("result chunks arrived out of order")
                data += chunk.data
                digest = chunk.sha256
        except grpc.RpcError as error:
            raise ServerError(error) from None
        if digest and hashlib.sha256(data).hexdigest() != digest:
            raise RuntimeError(f"result of job {job_id} is corrupt (sha256 mismatch)")
        result = pb.JobResult()
        result.ParseFromString(bytes(data))
        return result

    # -- the pipeline --------------------------------------------------------------------------
    def pose(self, asset: Union[str, bytes, os.PathLike], prompt: str = "", *,
             on_progress: Optional[ProgressCallback] = None, job_id: str = "", steps: int = 0,
             seed: int = 0, priority: int = 0, more_prompts: Sequence[str] = (),
             target_clip: str = "", target_time: float = 0.0,
             keypoint_method: str = "", preview_every: int = 0,
             previews_dir: Optional[str] = None) -> pb.ArticulateResult:
        """Poses a rigged asset from a text prompt (the Articulate RPC) and returns the posed GLB,
        per-joint rotations, target views and metrics. `asset` is a path, GLB bytes, or the
        sha256 of an uploaded asset. `more_prompts` pose the same asset again in the same job
        (results in `.more`, the source inversion reused); `target_clip`/`target_time` pose it to
        a frame of its own animation instead of a prompt (a run with a known answer);
        `preview_every`/`previews_dir` ask for previews and save them."""
        request = pb.ArticulateRequest(prompt=prompt, steps=steps, seed=seed,
                                       more_prompts=list(more_prompts), target_clip=target_clip,
                                       target_time=target_time, keypoint_method=keypoint_method,
                                       preview_every=preview_every)
        request.options.job_id = job_id
        request.options.priority = priority
        _set_asset(request.asset, asset)
        return self.submit(request).wait(on_progress, previews_dir).articulate


def _asset_bytes(asset: Union[str, bytes, os.PathLike]) -> bytes:
    if isinstance(asset, (bytes, bytearray)):
        return bytes(asset)
    with open(asset, "rb") as f:
        return f.read()


def _set_asset(target: pb.AssetInput, asset: Union[str, bytes, os.PathLike]) -> None:
    if isinstance(asset, str) and len(asset) == 64 and all(c in "0123456789abcdef" for c in asset) \
            and not os.path.exists(asset):
        target.sha256 = asset
        return
    target.data = _asset_bytes(asset)
    if not isinstance(asset, (bytes, bytearray)):
        target.filename = os.path.basename(os.fspath(asset))
