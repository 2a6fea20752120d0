"""BridgeExecutor: runs twin-approved actions on the robots through the bridge to nao_client.

The session validates each action with ``TwinGate.review`` and passes the approval it got to
:meth:`BridgeExecutor.execute_approved`. The plain :meth:`BridgeExecutor.execute` of the Executor
contract has no approval and therefore refuses: an unapproved action never leaves this process
(and nao_client would refuse it anyway).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from m2hri_edge.bridge.client import BridgeClient, BridgeError, BridgeTimeout
from m2hri_edge.execution.activity import SpeechActivity, speaking
from m2hri_edge.types import Action, ExecutionResult
from m2hri_wire.protocol import Message
from m2hri_wire.security import KeySettings

log = logging.getLogger(__name__)


def result_from_reply(agent: str, action: Action, reply: Message, duration_s: float) -> ExecutionResult:
    """Maps nao_client's final reply to an :class:`ExecutionResult`."""
    body = reply.body
    if reply.type == "done" and body.get("ok"):
        results = body.get("results") or [{}]
        detail = "; ".join(str(r.get("detail", "")) for r in results) or str(body.get("detail", "done"))
        return ExecutionResult(agent, action, ok=True, detail=detail, duration_s=duration_s)
    reason = str(body.get("reason", "failed"))
    reasons = (reason, *(str(r) for r in body.get("reasons", ())))
    detail = f"nao_client {reply.type} ({reason}): {body.get('detail', '')}"
    return ExecutionResult(agent, action, ok=False, detail=detail, duration_s=duration_s, reasons=reasons)


class BridgeExecutor:
    """The Executor for real robots (or the twin behind nao_client), one client per endpoint.

    Args:
        cfg: the app config; uses ``agents`` (name -> robot_id) and the ``bridge`` section.
        mirror: the controller twin's mirror (``TwinGate.mirror``): each action that ran is applied
            to it, so the gate reviews the next actions from where the robot really is.
        speech_activity: told when each speak action is sent and when nao_client reports it over
            (the microphone's ``SpeechInput``, so the robot's voice goes to barge-in detection).

    Example:
        >>> executor = BridgeExecutor(cfg, mirror=gate.mirror)
        >>> verdict, approval = gate.review(robot_id, [action])[0]
        >>> result = executor.execute_approved("Nova", action, approval)
    """

    def __init__(
        self,
        cfg: Any,
        mirror: Any | None = None,
        echo: Callable[[str], None] | None = None,
        speech_activity: SpeechActivity | None = None,
    ) -> None:
        self.cfg = cfg
        self.mirror = mirror
        self.echo = echo
        self.speech_activity = speech_activity
        bridge = cfg.bridge
        self._robots = {a.name: a.robot_id for a in cfg.agents}
        self._endpoints = {rid: bridge.endpoints.get(rid, bridge.endpoint) for rid in self._robots.values()}
        keys = KeySettings.from_config(bridge)
        self._clients: dict[str, BridgeClient] = {}
        try:
            for endpoint in sorted(set(self._endpoints.values())):
                self._clients[endpoint] = BridgeClient(
                    endpoint,
                    keys,
                    timeout_ms=bridge.timeout_ms,
                    retries=bridge.retries,
                    heartbeat_ms=bridge.heartbeat_ms,
                    max_message_bytes=bridge.max_message_bytes,
                )
        except Exception:
            self.close()
            raise

    def client_for(self, agent: str) -> tuple[str, BridgeClient]:
        """(robot_id, client) for an agent name."""
        try:
            robot = self._robots[agent]
        except KeyError:
            raise KeyError(f"unknown agent {agent!r}; agents are {', '.join(self._robots)}") from None
        return robot, self._clients[self._endpoints[robot]]

    def wait_connected(self, timeout_s: float = 5.0) -> bool:
        """True once every nao_client endpoint answered a heartbeat."""
        end = time.monotonic() + timeout_s
        return all(c.wait_connected(max(0.0, end - time.monotonic())) for c in self._clients.values())

    def execute(self, agent: str, action: Action) -> ExecutionResult:
        """Refuses: the bridge only carries twin-approved actions (use :meth:`execute_approved`)."""
        return ExecutionResult(
            agent,
            action,
            ok=False,
            detail="BridgeExecutor needs the twin's approval: call execute_approved(agent, action, approval) "
            "with the approval from TwinGate.review",
            reasons=("approval_missing",),
        )

    def execute_approved(
        self, agent: str, action: Action, approval: Mapping[str, Any] | None
    ) -> ExecutionResult:
        """Sends one approved action and blocks until nao_client reports it done or refused."""
        if approval is None:
            return self.execute(agent, action)
        robot, client = self.client_for(agent)
        bridge = self.cfg.bridge
        if self.echo is not None:
            # shown as the robot starts, like the recording executor's output
            self.echo(
                f"{agent}: {action.params.get('text', '')}"
                if action.name == "speak"
                else f"  [{agent} {action}]"
            )
        start = time.perf_counter()
        try:
            with speaking(self.speech_activity, agent, action.name):
                reply = client.command(
                    robot,
                    [(action.to_dict(), dict(approval))],
                    ttl_s=bridge.command_ttl_ms / 1000,
                    max_action_s=bridge.max_action_s,
                )
        except BridgeError as exc:
            # the command may or may not be running on the robot: halt it rather than guess
            self._try_stop(client, robot, f"no reply for {action.name}")
            return ExecutionResult(
                agent,
                action,
                ok=False,
                detail=str(exc),
                duration_s=time.perf_counter() - start,
                reasons=("bridge_timeout" if isinstance(exc, BridgeTimeout) else "bridge_error",),
            )
        result = result_from_reply(agent, action, reply, time.perf_counter() - start)
        if result.ok and self.mirror is not None:
            self._mirror(robot, action)
        return result

    def _mirror(self, robot: str, action: Action) -> None:
        assert self.mirror is not None  # the caller checks
        try:
            self.mirror.apply(robot, action.to_dict())
        except Exception as exc:  # the robot did it; a twin that cannot follow must be heard about
            log.error("the controller's twin could not mirror %s on %s: %s", action, robot, exc)

    def frame(self, agent: str, camera: str = "top") -> Any:
        """The robot's latest camera image as a numpy array (H, W, 3) uint8, or None on failure."""
        import numpy as np

        robot, client = self.client_for(agent)
        try:
            reply = client.frame(robot, camera)
        except BridgeError as exc:
            log.warning("no camera frame from %s: %s", agent, exc)
            return None
        if reply.type != "frame" or reply.blob is None:
            log.warning("no camera frame from %s: %s", agent, reply.body.get("detail", reply.type))
            return None
        h, w = int(reply.body["height"]), int(reply.body["width"])
        if len(reply.blob) != h * w * 3:
            log.warning("camera frame from %s has %d bytes, expected %d", agent, len(reply.blob), h * w * 3)
            return None
        return np.frombuffer(reply.blob, dtype=np.uint8).reshape(h, w, 3).copy()

    def events(self) -> list[dict[str, Any]]:
        """Robot events since the last call, as {"robot", "agent", "event", "data"} dicts."""
        by_robot = {rid: name for name, rid in self._robots.items()}
        out = []
        for client in self._clients.values():
            for msg in client.events():
                robot = str(msg.body["robot"])
                out.append(
                    {
                        "robot": robot,
                        "agent": by_robot.get(robot),
                        "event": msg.body["event"],
                        "data": dict(msg.body.get("data", {})),
                    }
                )
        return out

    def stop(self) -> None:
        """Emergency stop: halts every robot on every nao_client (all at once, each bounded)."""
        threads = [
            threading.Thread(
                target=self._try_stop, args=(c, "*", "emergency stop from the controller"), daemon=True
            )
            for c in self._clients.values()
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()

    def _try_stop(self, client: BridgeClient, robot: str, reason: str) -> None:
        try:
            client.stop(robot, reason)
        except BridgeError as exc:
            log.error("stop did not reach nao_client at %s: %s", client.endpoint, exc)

    def close(self) -> None:
        """Closes all connections (does not stop the robots: nao_client's watchdog does that)."""
        for client in self._clients.values():
            client.close()
        self._clients.clear()


def bridge_approval_key(cfg: Any) -> bytes:
    """The approval key the twin gate must sign with for this bridge (pass it to ``TwinGate``).

    In twin-only mode (``bridge.spawn_client``) the local keys are created first when missing.
    """
    from m2hri_wire import keys

    if cfg.bridge.spawn_client:
        from m2hri_edge.bridge.local import ensure_local_keys

        if cfg.bridge.insecure:
            if not keys.approval_key_path(cfg.bridge.keys_dir).exists():
                keys.write_approval_key(cfg.bridge.keys_dir)
        else:
            ensure_local_keys(cfg)
    return keys.load_approval_key(cfg.bridge.keys_dir)


def open_bridge_executor(
    cfg: Any,
    echo: Callable[[str], None] | None = None,
    gate: Any | None = None,
    connect_timeout_s: float = 10.0,
) -> tuple[BridgeExecutor, Callable[[], None]]:
    """The bridge executor for ``m2hri run``, and the function that closes it.

    With ``bridge.spawn_client`` it first starts nao_client on loopback (adapter ``bridge.adapter``,
    normally the twin); otherwise it connects to the configured nao_client. ``gate`` (a TwinGate
    signing with :func:`bridge_approval_key`) gets each action that ran mirrored into its twin.

    Raises:
        BridgeError: nao_client did not answer within ``connect_timeout_s``.
    """
    handle = None
    run_cfg = cfg
    if cfg.bridge.spawn_client:
        from m2hri_edge.bridge.local import spawn_local_client

        handle = spawn_local_client(cfg, adapter=cfg.bridge.adapter)
        run_cfg = handle.cfg
    try:
        executor = BridgeExecutor(run_cfg, mirror=getattr(gate, "mirror", None), echo=echo)
    except BaseException:  # Ctrl-C and SIGTERM too: the child must not outlive this
        if handle is not None:
            handle.stop()
        raise
    connected = False
    try:
        connected = executor.wait_connected(connect_timeout_s)
    finally:  # also on Ctrl-C and SIGTERM
        if not connected:
            executor.close()
            if handle is not None:
                handle.stop()
    if not connected:
        raise BridgeError(
            f"nao_client at {run_cfg.bridge.endpoint} did not answer within {connect_timeout_s:.0f} s; "
            "check `m2hri bridge status`, its keys (m2hri keys authorize) and that it runs"
        )

    def close() -> None:
        executor.close()
        if handle is not None:
            handle.stop()

    return executor, close
