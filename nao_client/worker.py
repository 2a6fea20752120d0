"""One robot's worker: runs its commands in order on its own thread, re-checking each step before it moves.

The worker hands every reply back to the server's loop over an inproc PUSH socket (ZMQ sockets are not
thread-safe, and only the loop owns the ROUTER); a stop bumps ``stop_epoch``, which cancels what was
queued before it.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import zmq

from m2hri_wire import protocol
from m2hri_wire.protocol import Message
from nao_client.adapters.base import AdapterError, RobotAdapter
from nao_client.guard import Refusal

if TYPE_CHECKING:
    from nao_client.server import NaoClientServer

log = logging.getLogger(__name__)


@dataclass
class Job:
    """One command queued for a robot: who sent it, the message, and the stop count when it was queued."""

    ident: bytes
    msg: Message
    stop_epoch: int


class RobotWorker:
    """Runs one robot's commands in order on its own thread."""

    def __init__(self, server: NaoClientServer, adapter: RobotAdapter) -> None:
        self.server = server
        self.adapter = adapter
        self.robot_id = adapter.robot_id
        self.jobs: queue.Queue[Job | None] = queue.Queue(maxsize=server.settings.queue_depth)
        self.stop_epoch = 0
        self.camera_lock = threading.Lock()
        self.thread = threading.Thread(target=self._run, name=f"nao-client-{self.robot_id}", daemon=True)

    def _run(self) -> None:
        push = self.server.ctx.socket(zmq.PUSH)
        push.linger = 0
        push.connect(self.server.wake_endpoint)
        try:
            while True:
                job = self.jobs.get()
                if job is None:
                    return
                try:
                    self._execute(push, job)
                except Exception as exc:  # a bug must not kill the robot's worker
                    log.exception("command %s failed unexpectedly", job.msg.id)
                    self._final(push, job, "error", reason="adapter_failed", detail=f"internal error: {exc}")
        finally:
            push.close(0)

    def _send(self, push: zmq.Socket[bytes], job: Job, kind: str, final: bool, **fields: Any) -> None:
        frames = protocol.encode(protocol.message(kind, job.msg.id, **fields))
        push.send_multipart([job.ident, b"F" if final else b"P", *frames])

    def _final(self, push: zmq.Socket[bytes], job: Job, kind: str, **fields: Any) -> None:
        self._send(push, job, kind, True, **fields)

    def _execute(self, push: zmq.Socket[bytes], job: Job) -> None:
        body = job.msg.body
        if job.stop_epoch != self.stop_epoch:
            # journaled: a retry after a restart must not bring a cancelled command back
            self.server.journal.ended(job.msg.id, False)
            self._final(
                push, job, "rejected", reason="stopped", detail="cancelled by a stop before it started"
            )
            return
        if time.time() > body["deadline"]:
            late = time.time() - body["deadline"]
            self._final(
                push,
                job,
                "rejected",
                reason="expired",
                detail=f"deadline passed {late:.3f} s before it could start",
            )
            return
        guard = self.server.guard
        journal = self.server.journal
        journal.started(job.msg.id)
        results: list[dict[str, Any]] = []
        start = time.perf_counter()
        ok = False
        try:
            for index, step in enumerate(body["steps"]):
                action = step["action"]
                # the approval again (it may have expired in the queue), then the validator
                refusal = guard.check_approval(self.robot_id, action, step.get("approval"))
                if refusal is None and not guard.consume(step["approval"]):
                    refusal = Refusal(
                        "approval_invalid", "twin approval refused (reused): already used", ("reused",)
                    )
                refusal = refusal or guard.validate(self.robot_id, action)
                if refusal is not None:
                    self._final(
                        push,
                        job,
                        "rejected",
                        reason=refusal.code,
                        step=index,
                        reasons=list(refusal.reasons),
                        detail=f"step {index} {action['name']}: {refusal.detail}",
                    )
                    return
                if job.stop_epoch != self.stop_epoch:
                    self._final(
                        push,
                        job,
                        "rejected",
                        reason="stopped",
                        step=index,
                        detail=f"stopped before step {index}",
                    )
                    return
                t0 = time.perf_counter()
                try:
                    detail = self.adapter.perform(action)
                except AdapterError as exc:
                    reason = "stopped" if job.stop_epoch != self.stop_epoch else "adapter_failed"
                    self._final(
                        push,
                        job,
                        "rejected" if reason == "stopped" else "error",
                        reason=reason,
                        detail=f"step {index} {action['name']}: {exc}",
                    )
                    return
                guard.commit(self.robot_id)
                result = {"ok": True, "detail": str(detail)[:500], "duration_s": time.perf_counter() - t0}
                results.append(result)
                if len(body["steps"]) > 1:
                    self._send(push, job, "progress", False, step=index, **result)
            ok = True
            self._final(push, job, "done", ok=True, results=results, duration_s=time.perf_counter() - start)
        finally:
            journal.ended(job.msg.id, ok)
