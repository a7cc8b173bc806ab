"""One Articulate job on the server, run on a worker thread so that Blender's UI never waits on
the network. The thread only talks gRPC (through articulate3d_client) and hands what happened to
the main thread through a queue; everything that touches Blender data reads that queue
(`JobSession.poll`) from a timer, a modal operator or a script. No bpy here."""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from typing import Any, Callable, List, Optional

from . import environment


@dataclass
class Update:
    """What the worker saw: kind is 'uploading', 'uploaded', 'event' (a JobEvent), 'result' (the
    ArticulateResult), 'error' (a ServerError or another exception) or 'finished' (always last)."""
    kind: str
    value: Any = None


@dataclass
class Connection:
    address: str
    token: str = ""
    tls: bool = False
    root_certificates: Optional[bytes] = None  # None: the system's roots

    def open(self):
        client = environment.client_module()
        return client.Client(self.address, token=self.token or None, tls=self.tls,
                             root_certificates=self.root_certificates)


def _is_unknown_asset(error) -> bool:
    grpc = environment.grpc_module()
    return error.code == grpc.StatusCode.NOT_FOUND and "not on this server" in error.details


class JobSession:
    """Starts a job (`start`) or re-attaches to one (`attach`), and cancels it (`cancel`)."""

    def __init__(self, connection: Connection, job_id: str):
        self.connection = connection
        self.job_id = job_id
        self._updates: "queue.Queue[Update]" = queue.Queue()
        self._thread: Optional[threading.Thread] = None
        self._client = None
        self._closed = threading.Event()
        self.finished = False
        self.state = 0  # the JobState last seen

    # -- worker side ------------------------------------------------------------------------------
    def _run(self, body: Callable[[Any], None]) -> None:
        try:
            self._client = self.connection.open()
            body(self._client)
        except Exception as error:  # every failure reaches the UI as an update, never a traceback
            if not self._closed.is_set():
                self._updates.put(Update("error", error))
        finally:
            if self._client is not None:
                self._client.close()
            self._updates.put(Update("finished"))

    def _follow(self, handle) -> None:
        for event in handle.events():
            self._updates.put(Update("event", event))
        pb = environment.pb_module()
        if handle.state == pb.JOB_STATE_SUCCEEDED:
            self._updates.put(Update("result", handle.result().articulate))

    def start(self, request, glb: bytes, sha256: str) -> None:
        """Submits `request` (an ArticulateRequest whose asset is `sha256`); the rig's bytes are
        uploaded only when the server does not have them yet (UploadAsset is content-addressed)."""
        client_module = environment.client_module()

        def body(client):
            try:
                self._follow(client.submit(request))
                return
            except client_module.ServerError as error:
                if not _is_unknown_asset(error):
                    raise
            self._updates.put(Update("uploading", len(glb)))
            try:
                client.upload(glb)
            except client_module.ServerError as error:
                error.during_upload = len(glb)  # errors.describe says it was the rig's upload
                raise
            self._updates.put(Update("uploaded", len(glb)))
            self._follow(client.submit(request))

        self._launch(body)

    def attach(self, after_sequence: int) -> None:
        """Follows an existing job from the event after `after_sequence` (WatchJob)."""
        self._launch(lambda client: self._follow(client.watch(self.job_id, after_sequence)))

    def _launch(self, body) -> None:
        self._thread = threading.Thread(target=self._run, args=(body,), name="articulate3d-job",
                                        daemon=True)
        self._thread.start()

    def cancel(self) -> None:
        """Asks the server to cancel the job; the stream then ends with the CANCELLED state. Runs
        on its own thread: a slow server must not stall the button."""
        connection, job_id, updates = self.connection, self.job_id, self._updates

        def request_cancel():
            try:
                with connection.open() as client:
                    client.cancel(job_id)
            except Exception as error:
                updates.put(Update("error", error))

        threading.Thread(target=request_cancel, name="articulate3d-cancel", daemon=True).start()

    def close(self) -> None:
        """Drops the connection without cancelling the job (it keeps running on the server and
        can be re-attached to)."""
        self._closed.set()
        if self._client is not None:
            self._client.close()

    # -- main-thread side -----------------------------------------------------------------------------
    def poll(self, timeout_s: float = 0.0) -> List[Update]:
        """Every update since the last poll (waiting up to `timeout_s` for the first one)."""
        updates: List[Update] = []
        try:
            updates.append(self._updates.get(timeout=timeout_s) if timeout_s > 0 else self._updates.get_nowait())
            while True:
                updates.append(self._updates.get_nowait())
        except queue.Empty:
            pass
        for update in updates:
            if update.kind == "finished":
                self.finished = True
        return updates
