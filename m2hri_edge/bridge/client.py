"""The controller's DEALER end of the bridge: requests with timeouts, bounded retries, heartbeats.

One I/O thread owns the socket (ZMQ sockets are not thread-safe); callers hand it requests through
a queue and wait on an event. A request is resent, with the same id, whenever ``timeout_ms`` passes
with no reply from nao_client; after ``retries`` silent resends it fails with :class:`BridgeTimeout`.
While nao_client answers (ack, progress) a running command is polled by resending it, which
nao_client answers from its reply cache without running it again, so a lost "done" is recovered.
Heartbeats go out every ``heartbeat_ms`` so nao_client's watchdog knows the controller is alive.

Authentication failures are invisible to a ZMQ client (it "connects" and queues), which is why
every wait here is bounded.
"""

from __future__ import annotations

import collections
import logging
import os
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from m2hri_wire import protocol
from m2hri_wire.protocol import Message, ProtocolError
from m2hri_wire.security import KeySettings, secure_client

log = logging.getLogger(__name__)


class BridgeError(RuntimeError):
    """The bridge cannot deliver a request."""


class BridgeTimeout(BridgeError):
    """No (final) reply arrived within the allowed attempts or time."""


@dataclass
class _Pending:
    body: dict[str, Any]
    frames: list[bytes]
    final_types: tuple[str, ...]
    give_up_at: float  # monotonic
    on_reply: Callable[[Message], None] | None = None
    attempts: int = 0
    last_sent: float = 0.0
    heard: bool = False
    done: threading.Event = field(default_factory=threading.Event)
    result: Message | None = None
    error: BaseException | None = None


class BridgeClient:
    """Talks to one nao_client endpoint.

    Args:
        endpoint: e.g. ``tcp://192.168.1.20:5757``.
        keys: this controller's key pair and nao_client's pinned public key (or insecure mode).
        timeout_ms: wait for any reply before resending.
        retries: silent resends before giving up.
        heartbeat_ms: heartbeat period.

    Example:
        >>> with BridgeClient("tcp://127.0.0.1:5757", KeySettings("data/keys")) as client:
        ...     reply = client.command("nao_a", [(action, approval)], ttl_s=5.0)
    """

    def __init__(
        self,
        endpoint: str,
        keys: KeySettings,
        *,
        timeout_ms: int = 2000,
        retries: int = 3,
        heartbeat_ms: int = 500,
        max_message_bytes: int = protocol.MAX_MESSAGE_BYTES,
    ) -> None:
        import zmq

        self.endpoint = endpoint
        self.timeout_s = timeout_ms / 1000
        self.retries = retries
        self.heartbeat_s = heartbeat_ms / 1000
        self.max_message_bytes = max_message_bytes
        self._zmq = zmq
        self._ctx = zmq.Context()
        self._sock = self._ctx.socket(zmq.DEALER)
        try:
            secure_client(self._sock, keys, endpoint)
        except Exception:
            self._sock.close(0)
            self._ctx.term()
            raise
        self._sock.linger = 0
        # queue nothing on a connection that is not up: a stale command must not burst out on reconnect
        self._sock.immediate = True
        self._sock.sndhwm = 1000
        self._sock.rcvhwm = 1000
        self._sock.maxmsgsize = protocol.MAX_FRAME_BYTES + max_message_bytes
        self._sock.connect(endpoint)
        self._submit: queue.Queue[_Pending] = queue.Queue()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._events: collections.deque[Message] = collections.deque(maxlen=256)
        self.last_heard = 0.0
        self.sent = 0
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"bridge-client-{endpoint}", daemon=True)
        self._thread.start()

    def __enter__(self) -> BridgeClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- public API ------------------------------------------------------------------------

    @property
    def server_alive(self) -> bool:
        """True when nao_client answered within the last three heartbeat periods."""
        return (
            self.last_heard > 0 and time.monotonic() - self.last_heard < 3 * self.heartbeat_s + self.timeout_s
        )

    def wait_connected(self, timeout_s: float) -> bool:
        """Waits until a heartbeat reply came back (the handshake and allow-list passed)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.server_alive:
                return True
            time.sleep(0.01)
        return self.server_alive

    def command(
        self,
        robot: str,
        steps: Sequence[tuple[Mapping[str, Any], Mapping[str, Any] | None]],
        *,
        ttl_s: float,
        max_action_s: float = 60.0,
        msg_id: str | None = None,
        on_reply: Callable[[Message], None] | None = None,
    ) -> Message:
        """Sends approved steps to ``robot`` and blocks until "done", "rejected" or "error".

        Raises:
            BridgeTimeout: nao_client stayed silent for all attempts, or the command ran past
                ``ttl_s + max_action_s * len(steps)``.
        """
        body = protocol.command(robot, steps, ttl_s=ttl_s, msg_id=msg_id)
        budget = ttl_s + max_action_s * len(steps)
        return self.request(body, protocol.FINAL_TYPES, budget, on_reply)

    def stop(
        self, robot: str = "*", reason: str = "stop requested", timeout_s: float | None = None
    ) -> Message:
        """Halts ``robot`` ("*" = all robots of this nao_client)."""
        body = protocol.message("stop", robot=robot, reason=reason)
        return self.request(body, ("stopped", "error"), timeout_s or self.timeout_s * (self.retries + 1))

    def frame(self, robot: str, camera: str = "top") -> Message:
        """The latest camera frame of ``robot``: a "frame" message whose ``blob`` is RGB bytes."""
        body = protocol.message("frame_request", robot=robot, camera=camera)
        return self.request(body, ("frame", "error"), self.timeout_s * (self.retries + 1))

    def events(self) -> list[Message]:
        """Robot events (fall, battery, touch, emergency stop) received since the last call."""
        out = []
        while self._events:
            out.append(self._events.popleft())
        return out

    def request(
        self,
        body: dict[str, Any],
        final_types: Sequence[str],
        budget_s: float,
        on_reply: Callable[[Message], None] | None = None,
    ) -> Message:
        """Sends ``body`` and waits for a reply of one of ``final_types`` (others go to ``on_reply``)."""
        if self._closing.is_set():
            raise BridgeError(f"bridge client for {self.endpoint} is closed")
        pending = _Pending(
            body, protocol.encode(body), tuple(final_types), time.monotonic() + budget_s, on_reply
        )
        self._submit.put(pending)
        self._wake()
        # the I/O thread enforces the budget; this outer bound only guards against a dead thread
        if not pending.done.wait(budget_s + self.timeout_s + 1.0):
            raise BridgeTimeout(f"bridge client thread for {self.endpoint} did not answer")
        if pending.error is not None:
            raise pending.error
        assert pending.result is not None
        return pending.result

    def close(self) -> None:
        """Stops the I/O thread and closes the socket without waiting on unsent messages."""
        if self._closing.is_set():
            return
        self._closing.set()
        self._wake()
        self._thread.join(2.0)
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except (BlockingIOError, OSError):
            pass  # a full pipe wakes the loop anyway; a closed one means the client is closing

    # -- I/O thread ------------------------------------------------------------------------

    def _loop(self) -> None:
        zmq = self._zmq
        poller = zmq.Poller()
        poller.register(self._sock, zmq.POLLIN)
        poller.register(self._wake_r, zmq.POLLIN)
        pending: dict[str, _Pending] = {}
        next_beat = 0.0
        try:
            while not self._closing.is_set():
                now = time.monotonic()
                if now >= next_beat:
                    self._send(protocol.encode(protocol.message("heartbeat")))
                    next_beat = now + self.heartbeat_s
                wait_s = next_beat - now
                for p in pending.values():
                    wait_s = min(wait_s, p.last_sent + self.timeout_s - now, p.give_up_at - now)
                ready = dict(poller.poll(max(0, int(wait_s * 1000) + 1)))
                if self._wake_r in ready:
                    try:
                        os.read(self._wake_r, 4096)
                    except BlockingIOError:
                        pass
                while True:
                    try:
                        p = self._submit.get_nowait()
                    except queue.Empty:
                        break
                    pending[p.body["id"]] = p
                    self._transmit(p)
                if self._sock in ready:
                    self._receive(pending)
                self._check_timers(pending)
        except Exception as exc:  # never leave a caller waiting forever on a dead thread
            log.exception("bridge client loop failed")
            for p in pending.values():
                p.error = BridgeError(f"bridge client failed: {exc}")
                p.done.set()
        finally:
            while True:  # requests handed over while the loop was ending
                try:
                    p = self._submit.get_nowait()
                except queue.Empty:
                    break
                pending[p.body["id"]] = p
            for p in pending.values():
                if not p.done.is_set():
                    p.error = BridgeError(f"bridge client for {self.endpoint} closed while waiting")
                    p.done.set()
            self._sock.close(0)
            self._ctx.term()

    def _send(self, frames: list[bytes]) -> bool:
        try:
            self._sock.send_multipart(frames, self._zmq.NOBLOCK)
            self.sent += 1
            return True
        except self._zmq.Again:
            return False  # not connected (yet): the retry timer covers it

    def _transmit(self, p: _Pending) -> None:
        p.attempts += 1
        p.last_sent = time.monotonic()
        self._send(p.frames)

    def _receive(self, pending: dict[str, _Pending]) -> None:
        zmq = self._zmq
        for _ in range(1000):
            try:
                frames = self._sock.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return
            try:
                msg = protocol.decode(
                    frames,
                    max_bytes=self.max_message_bytes,
                    max_blob_bytes=protocol.MAX_FRAME_BYTES,
                    allowed=protocol.REPLY_TYPES,
                )
            except ProtocolError as exc:
                log.warning("ignored a malformed reply from nao_client: %s", exc)
                continue
            self.last_heard = time.monotonic()
            if msg.type == "event":
                self._events.append(msg)
                continue
            p = pending.get(msg.id)
            if p is None:
                continue  # a heartbeat reply, or a late duplicate of something already answered
            if msg.type in p.final_types:
                p.result = msg
                del pending[msg.id]
                p.done.set()
                continue
            # ack / progress: nao_client has it; poll again later instead of counting a silent retry
            p.heard = True
            p.attempts = 0
            if p.on_reply is not None:
                try:
                    p.on_reply(msg)
                except Exception:
                    log.exception("progress callback failed")

    def _check_timers(self, pending: dict[str, _Pending]) -> None:
        now = time.monotonic()
        for msg_id, p in list(pending.items()):
            if now >= p.give_up_at:
                p.error = BridgeTimeout(
                    f"{p.body['type']} {msg_id} got no final reply from nao_client at {self.endpoint} "
                    f"within its time budget"
                )
            elif now - p.last_sent >= self.timeout_s:
                if p.attempts > self.retries:
                    p.error = BridgeTimeout(
                        f"no reply from nao_client at {self.endpoint} after {p.attempts} attempts "
                        f"{self.timeout_s * 1000:.0f} ms apart; is it running, and is this controller's "
                        "public key in its allow-list (m2hri keys authorize)?"
                    )
                else:
                    self._transmit(p)
                    continue
            else:
                continue
            del pending[msg_id]
            p.done.set()
