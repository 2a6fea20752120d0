"""nao_client's ROUTER server: receives approved commands, checks them, runs them once, replies.

One loop thread owns the ROUTER socket (ZMQ sockets are not thread-safe); each robot has a worker
thread with a bounded queue that runs its commands in order, so two robots act at the same time
while one robot never runs two commands at once. Workers hand replies back to the loop over an
inproc PUSH/PULL pair. The loop also answers heartbeats and sends its own to the controllers it
hears from, runs the watchdog (:mod:`nao_client.watchdog`: a robot stops when the controller
whose command moves it has been silent for ``watchdog_ms``, whatever other controllers send) and
forwards robot events to the controllers.

What happens to a command, in order:

1. decode (size, JSON, schema, version) -- anything invalid is answered "error" or dropped;
2. a known id gets its cached reply again (a retry or duplicate never runs twice); an id that the
   journal shows was started before a restart gets "interrupted";
3. deadline, clock skew, the command's age against nao_client's own ``command_ttl_ms``
   (:mod:`nao_client.deadlines`), robot, and the twin's approval of every step are checked -> "rejected";
4. "ack", then the robot's worker re-checks the deadline and, per step, the approval (it may
   have expired in the queue) and the twin's validator against its own model of the robot,
   executes the step, sends "progress" per step and "done" (or "rejected"/"error") at the end.
"""

from __future__ import annotations

import itertools
import json
import logging
import queue
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import zmq

from m2hri_wire import protocol
from m2hri_wire.protocol import Message, ProtocolError, ReplyCache
from m2hri_wire.security import KeySettings, secure_server
from nao_client.adapters.base import RobotAdapter
from nao_client.deadlines import refuse_late
from nao_client.guard import Guard
from nao_client.journal import Journal
from nao_client.watchdog import Watchdog
from nao_client.worker import Job, RobotWorker

log = logging.getLogger(__name__)
_WAKE_ENDPOINTS = itertools.count()


@dataclass(frozen=True)
class ServerSettings:
    """The server's bounds; built from :class:`m2hri_wire.settings.BridgeConfig` by :meth:`from_config`."""

    bind: str
    keys: KeySettings
    watchdog_ms: int = 1500
    heartbeat_ms: int = 500
    max_message_bytes: int = protocol.MAX_MESSAGE_BYTES
    reply_cache: int = 4096
    queue_depth: int = 32
    max_clock_skew_ms: int = 2000
    command_ttl_ms: int = 5000
    state_dir: str = "data/nao_client"

    @classmethod
    def from_config(cls, bridge: Any, **overrides: Any) -> ServerSettings:
        values = dict(
            bind=bridge.bind or bridge.endpoint,
            keys=KeySettings.from_config(bridge),
            watchdog_ms=bridge.watchdog_ms,
            heartbeat_ms=bridge.heartbeat_ms,
            max_message_bytes=bridge.max_message_bytes,
            reply_cache=bridge.reply_cache,
            queue_depth=bridge.queue_depth,
            max_clock_skew_ms=bridge.max_clock_skew_ms,
            command_ttl_ms=bridge.command_ttl_ms,
            state_dir=bridge.state_dir,
        )
        values.update(overrides)
        return cls(**values)


class NaoClientServer:
    """The ROUTER end of the bridge, serving one or more robots.

    Args:
        settings: endpoint, keys and bounds.
        adapters: one adapter per robot id served.
        guard: approval check and re-validation (see :mod:`nao_client.guard`).

    Use :meth:`start` / :meth:`close` (tests, embedding) or :meth:`serve` (blocks until
    :meth:`request_shutdown`, e.g. from a SIGTERM handler).
    """

    def __init__(self, settings: ServerSettings, adapters: Mapping[str, RobotAdapter], guard: Guard) -> None:
        if not adapters:
            raise ValueError("nao_client needs at least one robot adapter")
        self.settings = settings
        self.guard = guard
        self.adapters = dict(adapters)
        self.ctx = zmq.Context()
        self.router = self.ctx.socket(zmq.ROUTER)
        self.router.linger = 0
        self.router.rcvhwm = 1000
        self.router.sndhwm = 1000
        # libzmq drops a peer that sends a frame above this before it is ever buffered whole
        self.router.maxmsgsize = settings.max_message_bytes
        self._auth = None
        try:
            self._auth = secure_server(self.ctx, self.router, settings.keys, settings.bind)
            self.port = self._bind(settings.bind)
        except Exception:
            self._close_sockets()
            raise
        self.wake_endpoint = f"inproc://nao-client-replies-{id(self)}-{next(_WAKE_ENDPOINTS)}"
        self.pull = self.ctx.socket(zmq.PULL)
        self.pull.linger = 0
        self.pull.bind(self.wake_endpoint)
        self.cache = ReplyCache(settings.reply_cache)
        try:
            self.journal = Journal(
                f"{settings.state_dir}/journal-{'-'.join(sorted(self.adapters))}.log", settings.reply_cache
            )
        except OSError as exc:
            self._close_sockets()
            raise OSError(
                f"bridge.state_dir {settings.state_dir!r}: cannot write the command journal: {exc}"
            ) from None
        self._finish_lock = threading.Lock()
        self.workers = {rid: RobotWorker(self, a) for rid, a in self.adapters.items()}
        self.peers: dict[bytes, float] = {}
        self.last_controller = 0.0  # monotonic time of the last controller message; 0 = none yet
        self.watchdog = Watchdog(settings.watchdog_ms / 1000)
        self.watchdog_trips = 0
        self.dropped = 0
        self._shutdown = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False

    def _bind(self, endpoint: str) -> int:
        if endpoint.endswith(":0"):
            port = self.router.bind_to_random_port(endpoint.rsplit(":", 1)[0])
            return int(port)
        self.router.bind(endpoint)
        return int(endpoint.rsplit(":", 1)[1]) if endpoint.startswith("tcp://") else 0

    @property
    def endpoint(self) -> str:
        """The endpoint controllers connect to (with the real port when bound to port 0)."""
        host = self.settings.bind.rsplit(":", 1)[0].replace("0.0.0.0", "127.0.0.1").replace("*", "127.0.0.1")
        return f"{host}:{self.port}"

    # -- lifecycle -------------------------------------------------------------------------

    def start(self) -> NaoClientServer:
        """Serves on a background thread; returns self."""
        self._thread = threading.Thread(target=self.serve, name="nao-client-loop", daemon=True)
        self._thread.start()
        return self

    def request_shutdown(self) -> None:
        """Asks the loop to stop motion and exit (safe from signal handlers and other threads)."""
        self._shutdown.set()

    def close(self, timeout_s: float = 1.5) -> None:
        """Stops serving, halts every robot, and releases sockets without waiting on unsent data."""
        self._shutdown.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self._finish()

    def serve(self) -> None:
        """The loop; returns after :meth:`request_shutdown`, with all motion stopped."""
        for worker in self.workers.values():
            worker.thread.start()
        poller = zmq.Poller()
        poller.register(self.router, zmq.POLLIN)
        poller.register(self.pull, zmq.POLLIN)
        tick_ms = max(5, min(50, self.settings.watchdog_ms // 10, self.settings.heartbeat_ms))
        next_events = next_beat = 0.0
        try:
            while not self._shutdown.is_set():
                ready = dict(poller.poll(tick_ms))
                if self.pull in ready:
                    self._drain_replies()
                if self.router in ready:
                    self._drain_requests()
                now = time.monotonic()
                self._watchdog(now)
                if now >= next_events:
                    self._forward_events()
                    next_events = now + 0.1
                if now >= next_beat:
                    # nao_client's own heartbeat: controllers learn it is alive even if their pings are lost
                    for ident in self._live_peers():
                        self._reply(ident, "heartbeat", None, server_time=time.time())
                    next_beat = now + self.settings.heartbeat_ms / 1000
        finally:
            self._finish()

    def _finish(self) -> None:
        with self._finish_lock:  # the loop's exit and close() may both get here
            if self._closed:
                return
            self._closed = True
        self.stop_all("nao_client shutting down")
        for worker in self.workers.values():
            try:
                worker.jobs.put_nowait(None)
            except queue.Full:
                pass
        self._close_sockets()
        self.journal.close()

    def _close_sockets(self) -> None:
        for sock in (getattr(self, "router", None), getattr(self, "pull", None)):
            if sock is not None:
                sock.close(0)
        if self._auth is not None:
            self._auth.stop()
        # workers' PUSH sockets use linger 0; term would still wait for them, so don't block on it
        threading.Thread(target=self.ctx.term, daemon=True).start()

    # -- motion control --------------------------------------------------------------------

    def stop_all(self, why: str, robots: list[str] | None = None, bound_s: float = 1.0) -> list[str]:
        """Halts the given robots (default: all) at once, cancelling their queued commands.

        Each robot is stopped on its own thread and this waits at most ``bound_s``: a robot whose
        link hangs must not delay stopping the other (nor SIGTERM's 2 s exit).
        """
        chosen = robots or list(self.workers)
        threads = []
        for rid in chosen:
            worker = self.workers[rid]
            worker.stop_epoch += 1
            t = threading.Thread(target=self._stop_one, args=(worker,), name=f"stop-{rid}", daemon=True)
            t.start()
            threads.append(t)
        end = time.monotonic() + bound_s
        for t in threads:
            t.join(max(0.0, end - time.monotonic()))
        log.warning("stopped %s: %s", ", ".join(chosen), why)
        return chosen

    @staticmethod
    def _stop_one(worker: RobotWorker) -> None:
        try:
            worker.adapter.stop()
        except Exception:  # a robot that cannot be reached must not stop the others
            log.exception("stop failed on %s", worker.robot_id)

    def _watchdog(self, now: float) -> None:
        for trip in self.watchdog.expired(now):
            self.watchdog_trips += 1
            self.stop_all(trip.why, list(trip.robots) if trip.robots is not None else None)

    # -- replies from workers --------------------------------------------------------------

    def _drain_replies(self) -> None:
        while True:
            try:
                ident, flag, *frames = self.pull.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return
            if flag == b"F":
                cmd_id = _reply_id(frames)
                self.cache.put(cmd_id, frames, finished=True)
                self.watchdog.motion_ended(cmd_id)
            self._send(ident, frames)

    def _send(self, ident: bytes, frames: list[bytes]) -> None:
        try:
            self.router.send_multipart([ident, *frames], zmq.NOBLOCK)
        except zmq.ZMQError:
            # a peer that went away or does not read: its replies are dropped, the robot is unaffected
            self.dropped += 1

    def _reply(self, ident: bytes, kind: str, msg_id: str | None, **fields: Any) -> list[bytes]:
        frames = protocol.encode(protocol.message(kind, msg_id, **fields))
        self._send(ident, frames)
        return frames

    # -- requests --------------------------------------------------------------------------

    def _drain_requests(self) -> None:
        for _ in range(1000):  # bounded so replies and the watchdog get their turn in a flood
            try:
                parts = self.router.recv_multipart(zmq.NOBLOCK, copy=True)
            except zmq.Again:
                return
            if len(parts) < 2:
                continue
            ident, frames = parts[0], parts[1:]
            try:
                msg = protocol.decode(
                    frames, max_bytes=self.settings.max_message_bytes, allowed=protocol.REQUEST_TYPES
                )
            except ProtocolError as exc:
                # tell a peer that spoke the protocol what was wrong; junk without an id gets nothing
                if exc.msg_id is not None:
                    self._reply(ident, "error", exc.msg_id, reason=exc.reason, detail=exc.detail[:300])
                continue
            self.last_controller = time.monotonic()
            self.watchdog.heard(ident, self.last_controller)
            # most recently heard last; a reconnecting DEALER gets a new identity, so keep this bounded
            self.peers.pop(ident, None)
            self.peers[ident] = self.last_controller
            if len(self.peers) > 64:
                self.peers.pop(next(iter(self.peers)))
            handler = getattr(self, f"_on_{msg.type}")
            handler(ident, msg)

    def _on_heartbeat(self, ident: bytes, msg: Message) -> None:
        self._reply(ident, "heartbeat", msg.id, server_time=time.time())

    def _on_stop(self, ident: bytes, msg: Message) -> None:
        robot = msg.body["robot"]
        if robot != "*" and robot not in self.workers:
            self._reply(ident, "error", msg.id, reason="unknown_robot", detail=self._unknown(robot))
            return
        stopped = self.stop_all(msg.body.get("reason", "stop requested"), None if robot == "*" else [robot])
        self._reply(ident, "stopped", msg.id, robots=stopped)

    def _on_frame_request(self, ident: bytes, msg: Message) -> None:
        robot = msg.body["robot"]
        worker = self.workers.get(robot)
        if worker is None:
            self._reply(ident, "error", msg.id, reason="unknown_robot", detail=self._unknown(robot))
            return
        camera = msg.body.get("camera", "top")
        # one grab in flight per robot: a flood of requests must not become a flood of threads
        if not worker.camera_lock.acquire(blocking=False):
            self._reply(ident, "error", msg.id, reason="busy", detail=f"a frame of {robot} is being read")
            return
        threading.Thread(target=self._grab_frame, args=(worker, ident, msg.id, camera), daemon=True).start()

    def _grab_frame(self, worker: RobotWorker, ident: bytes, msg_id: str, camera: str) -> None:
        # frames are slow on a real robot (tens of ms): grab them off the loop thread
        push = self.ctx.socket(zmq.PUSH)
        push.linger = 0
        try:
            push.connect(self.wake_endpoint)
            try:
                frame = worker.adapter.frame(camera)
                body = protocol.message(
                    "frame",
                    msg_id,
                    robot=worker.robot_id,
                    camera=camera,
                    width=frame.width,
                    height=frame.height,
                    encoding="rgb8",
                    ok=True,
                )
                frames = protocol.encode(body, frame.rgb)
            except Exception as exc:
                frames = protocol.encode(
                    protocol.message("error", msg_id, reason="adapter_failed", detail=f"camera: {exc}")
                )
            push.send_multipart([ident, b"P", *frames])
        except zmq.ZMQError:
            pass  # shutting down
        finally:
            push.close(0)
            worker.camera_lock.release()

    def _unknown(self, robot: str) -> str:
        return f"robot {robot!r} is not served here; this nao_client serves {', '.join(sorted(self.workers))}"

    def _on_command(self, ident: bytes, msg: Message) -> None:
        body = msg.body
        cached = self.cache.get(msg.id)
        if cached is not None:
            finished, frames = cached
            if finished:
                self._send(ident, frames)
            else:
                self._reply(ident, "ack", msg.id, robot=body["robot"], duplicate=True)
            return
        past = self.journal.status(msg.id)
        if past is not None:
            # seen before a restart: never run it again
            if past == "ok":
                frames = self._reply(
                    ident, "done", msg.id, ok=True, results=[], detail="completed before nao_client restarted"
                )
            else:
                what = (
                    "while this command ran"
                    if past == "started"
                    else "after this command failed or was cancelled"
                )
                frames = self._reply(
                    ident,
                    "error",
                    msg.id,
                    reason="interrupted",
                    detail=f"nao_client restarted {what}; it is not run again",
                )
            self.cache.put(msg.id, frames, finished=True)
            return
        refusal = self._admit(body)
        if refusal is not None:
            reason, detail = refusal
            frames = self._reply(ident, "rejected", msg.id, reason=reason, detail=detail)
            self.cache.put(msg.id, frames, finished=True)
            return
        worker = self.workers[body["robot"]]
        job = Job(ident, msg, worker.stop_epoch)
        try:
            worker.jobs.put_nowait(job)
        except queue.Full:
            # not cached: the same command may be retried once the queue has room
            self._reply(
                ident,
                "rejected",
                msg.id,
                reason="busy",
                detail=f"{body['robot']} already has {self.settings.queue_depth} commands queued",
            )
            return
        self.watchdog.motion_started(ident, msg.id, body["robot"])
        frames = self._reply(ident, "ack", msg.id, robot=body["robot"], queued=worker.jobs.qsize())
        self.cache.put(msg.id, frames, finished=False)

    def _admit(self, body: Mapping[str, Any]) -> tuple[str, str] | None:
        now = time.time()
        robot = body["robot"]
        if robot not in self.workers:
            return "unknown_robot", self._unknown(robot)
        late = refuse_late(
            issued_at=body["issued_at"],
            deadline=body["deadline"],
            now=now,
            ttl_ms=self.settings.command_ttl_ms,
            skew_ms=self.settings.max_clock_skew_ms,
        )
        if late is not None:
            return late
        for index, step in enumerate(body["steps"]):
            refusal = self.guard.check_approval(robot, step["action"], step.get("approval"))
            if refusal is not None:
                return refusal.code, f"step {index} {step['action']['name']}: {refusal.detail}"
        return None

    def _live_peers(self) -> list[bytes]:
        """Controllers heard from within ten heartbeat periods."""
        horizon = time.monotonic() - 10 * self.settings.heartbeat_ms / 1000
        return [ident for ident, seen in self.peers.items() if seen >= horizon]

    def _forward_events(self) -> None:
        live = self._live_peers()
        for rid, worker in self.workers.items():
            try:
                events = worker.adapter.poll_events()
            except Exception:
                log.exception("reading events from %s failed", rid)
                continue
            for event in events:
                if event.kind == "emergency_stop" or event.kind == "fall":
                    self.stop_all(f"{rid} reported {event.kind}", [rid])
                for ident in live:
                    self._reply(ident, "event", None, robot=rid, event=event.kind, data=dict(event.data))


def _reply_id(frames: list[bytes]) -> str:
    # our own, already validated reply
    return str(json.loads(frames[0])["id"])
