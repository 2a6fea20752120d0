"""The bridge over real ZMQ sockets on loopback: authentication, exactly-once, deadlines, approvals."""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest
import zmq

from m2hri_edge.bridge.client import BridgeTimeout
from m2hri_edge.bridge.testing import approve
from m2hri_wire import keys, protocol
from m2hri_wire.security import KeySettings
from nao_client.adapters.base import RobotEvent
from nao_client.adapters.recording import RecordingAdapter
from nao_client.testing import wait_for

HEAD = {"name": "head", "params": {"yaw_rad": 0.3, "pitch_rad": 0.0, "duration_s": 1.0}}

SPEAK = {"name": "speak", "params": {"text": "hello"}}


def raw_dealer(cfg, endpoint: str, ctx: zmq.Context) -> zmq.Socket:
    """A bare DEALER with the controller's keys, to send exact frames (duplicates, floods)."""
    sock = ctx.socket(zmq.DEALER)
    sock.linger = 0
    s = KeySettings.from_config(cfg.bridge)
    if not cfg.bridge.insecure:
        pair = keys.load_pair(s.keys_dir, s.client_key)
        sock.curve_secretkey, sock.curve_publickey = pair.secret, pair.public
        sock.curve_serverkey = keys.load_public(keys.public_path(s.keys_dir, s.server_key))
    sock.connect(endpoint)
    return sock


def recv_all(sock: zmq.Socket, until: int, timeout_s: float = 5.0) -> list[dict]:
    """Replies (not heartbeats) until ``until`` arrived or the time is up."""
    out: list[dict] = []
    end = time.monotonic() + timeout_s
    while len(out) < until and time.monotonic() < end:
        if sock.poll(50):
            body = json.loads(sock.recv_multipart()[0])
            if body["type"] != "heartbeat":
                out.append(body)
    return out


# -- authentication ------------------------------------------------------------------------------


def test_allowed_controller_runs_an_approved_action(cfg, make_server, make_client):
    server = make_server(cfg)
    client = make_client(cfg, server.endpoint)
    assert client.wait_connected(5.0)
    reply = client.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0)
    assert reply.type == "done" and reply.body["ok"] is True
    assert server.adapters["nao_a"].performed == [SPEAK]
    assert server.adapters["nao_b"].performed == []


def test_unknown_key_delivers_nothing(cfg, make_server, make_client, tmp_path):
    server = make_server(cfg)
    intruder_dir = tmp_path / "intruder"
    keys.generate(intruder_dir, "controller")
    (intruder_dir / "nao_client.key").write_bytes(
        keys.public_path(cfg.bridge.keys_dir, "nao_client").read_bytes()
    )
    intruder = make_client(cfg, server.endpoint, keys=KeySettings(str(intruder_dir)), retries=1)
    with pytest.raises(BridgeTimeout, match="allow-list"):
        intruder.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0)
    assert not intruder.server_alive
    assert server.adapters["nao_a"].performed == [] and server.last_controller == 0.0
    # the allowed controller is unaffected
    ok = make_client(cfg, server.endpoint)
    assert ok.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0).type == "done"


def test_plain_client_delivers_nothing_to_a_curve_server(cfg, make_server, make_client):
    server = make_server(cfg)
    plain = make_client(cfg, server.endpoint, keys=KeySettings(cfg.bridge.keys_dir, insecure=True), retries=1)
    with pytest.raises(BridgeTimeout):
        plain.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0)
    assert server.adapters["nao_a"].performed == [] and server.last_controller == 0.0


def test_raw_tcp_bytes_deliver_nothing(cfg, make_server, make_client):
    server = make_server(cfg)
    command = protocol.encode(protocol.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0))[
        0
    ]
    greeting = b"\xff" + b"\x00" * 8 + b"\x7f\x03\x00NULL" + b"\x00" * 16 + b"\x00" * 32
    for payload in (command, b"\x00" * 4096, greeting + command, b"GET / HTTP/1.0\r\n\r\n"):
        with socket.create_connection(("127.0.0.1", server.port), timeout=2) as s:
            s.sendall(payload)
            s.settimeout(0.3)
            try:
                s.recv(4096)
            except (TimeoutError, ConnectionResetError):
                pass
    time.sleep(0.2)
    assert server.adapters["nao_a"].performed == [] and server.last_controller == 0.0
    client = make_client(cfg, server.endpoint)
    assert client.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0).type == "done"


# -- exactly once ----------------------------------------------------------------------------------


def test_duplicated_command_executes_once_and_gets_the_cached_reply(cfg, make_server):
    server = make_server(cfg)
    ctx = zmq.Context()
    sock = raw_dealer(cfg, server.endpoint, ctx)
    try:
        frames = protocol.encode(
            protocol.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0)
        )
        sock.send_multipart(frames)
        sock.send_multipart(frames)
        first = recv_all(sock, 3)
        sock.send_multipart(frames)  # once more, after it finished
        later = recv_all(sock, 1)
    finally:
        sock.close(0)
        ctx.term()
    assert server.adapters["nao_a"].performed == [SPEAK]
    kinds = [r["type"] for r in first]
    assert kinds.count("done") == 1 and "ack" in kinds
    done = next(r for r in first if r["type"] == "done")
    assert later == [done]  # byte-identical cached reply


class DroppingProxy:
    """ROUTER<->DEALER relay that drops the first ``n`` replies to commands (ack, done...)."""

    def __init__(self, backend: str, drop: int) -> None:
        self.ctx = zmq.Context()
        self.front = self.ctx.socket(zmq.ROUTER)
        self.front.linger = 0
        self.port = self.front.bind_to_random_port("tcp://127.0.0.1")
        self.back = self.ctx.socket(zmq.DEALER)
        self.back.linger = 0
        self.back.connect(backend)
        self.drop = drop
        self.dropped: list[str] = []
        self.ident = b""
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.front, zmq.POLLIN)
        poller.register(self.back, zmq.POLLIN)
        while not self._stop.is_set():
            for sock, _ in poller.poll(20):
                if sock is self.front:
                    self.ident, *frames = self.front.recv_multipart()
                    self.back.send_multipart(frames)
                else:
                    frames = self.back.recv_multipart()
                    kind = json.loads(frames[0])["type"]
                    if kind != "heartbeat" and len(self.dropped) < self.drop:
                        self.dropped.append(kind)
                        continue
                    self.front.send_multipart([self.ident, *frames])
        self.front.close(0)
        self.back.close(0)
        self.ctx.term()

    def close(self) -> None:
        self._stop.set()
        self.thread.join(2)


def test_dropped_replies_are_retried_and_the_action_still_runs_once(tmp_path, make_server, make_client):
    from m2hri_edge.bridge.testing import lab_config

    cfg = lab_config(tmp_path, insecure=True)
    server = make_server(cfg)
    proxy = DroppingProxy(server.endpoint, drop=2)  # the ack and the done of the first attempt
    try:
        client = make_client(cfg, f"tcp://127.0.0.1:{proxy.port}", timeout_ms=200, retries=5)
        reply = client.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0)
    finally:
        proxy.close()
    assert proxy.dropped == ["ack", "done"]
    assert reply.type == "done" and reply.body["ok"] is True
    assert server.adapters["nao_a"].performed == [SPEAK]


# -- deadlines, approvals, re-validation -----------------------------------------------------------


def test_expired_command_is_rejected_and_never_runs(cfg, make_server, make_client):
    server = make_server(cfg)
    client = make_client(cfg, server.endpoint)
    reply = client.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=-0.1)
    assert reply.type == "rejected" and reply.body["reason"] == "expired"
    assert server.adapters["nao_a"].performed == [] and server.adapters["nao_a"].started == []


def test_command_whose_deadline_passes_in_the_queue_never_starts(cfg, make_server, make_client):
    walk = {"name": "walk_to", "params": {"x_m": 0.1, "y_m": 0.0, "theta_rad": 0.0}}
    adapters = {r: RecordingAdapter(r, {"walk_to": 0.8}) for r in ("nao_a", "nao_b")}
    server = make_server(cfg, adapters)
    client = make_client(cfg, server.endpoint)
    results: dict[str, object] = {}
    t = threading.Thread(
        target=lambda: results.update(
            walk=client.command("nao_a", [(walk, approve(cfg, "nao_a", walk))], ttl_s=5.0)
        )
    )
    t.start()
    assert wait_for(lambda: len(adapters["nao_a"].started) == 1)
    late = client.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=0.2)
    t.join(5)
    assert late.type == "rejected" and late.body["reason"] == "expired"
    assert "before it could start" in late.body["detail"]
    assert results["walk"].type == "done"
    assert adapters["nao_a"].performed == [walk]


@pytest.mark.parametrize(
    ("case", "reason", "words"),
    [
        ("missing", "approval_missing", "no twin approval"),
        ("altered", "approval_invalid", "action_changed"),
        ("other_robot", "approval_invalid", "wrong_robot"),
        ("forged", "approval_invalid", "bad_mac"),
        ("expired", "approval_invalid", "expired"),
    ],
)
def test_action_without_a_valid_approval_is_rejected(cfg, make_server, make_client, case, reason, words):
    server = make_server(cfg)
    client = make_client(cfg, server.endpoint)
    action = dict(HEAD)
    approval = approve(cfg, "nao_a", HEAD)
    if case == "missing":
        approval = None
    elif case == "altered":
        action = {"name": "head", "params": {**HEAD["params"], "yaw_rad": 1.5}}
    elif case == "other_robot":
        approval = approve(cfg, "nao_b", HEAD)
    elif case == "forged":
        approval = {**approval, "expires_at": approval["expires_at"] + 3600}
    elif case == "expired":
        approval = approve(cfg, "nao_a", HEAD, ttl_s=0.01)
        time.sleep(0.05)
    reply = client.command("nao_a", [(action, approval)], ttl_s=5.0)
    assert reply.type == "rejected" and reply.body["reason"] == reason
    assert words in reply.body["detail"]
    assert server.adapters["nao_a"].started == []


def test_an_approval_runs_one_command_only(cfg, make_server, make_client):
    server = make_server(cfg)
    client = make_client(cfg, server.endpoint)
    approval = approve(cfg, "nao_a", SPEAK)
    assert client.command("nao_a", [(SPEAK, approval)], ttl_s=5.0).type == "done"
    replay = client.command("nao_a", [(SPEAK, approval)], ttl_s=5.0)  # a new command id, the same approval
    assert replay.type == "rejected" and replay.body["reason"] == "approval_invalid"
    assert "reused" in replay.body["detail"]
    twice = client.command("nao_a", [(SPEAK, a := approve(cfg, "nao_a", SPEAK)), (SPEAK, a)], ttl_s=5.0)
    assert twice.type == "rejected" and twice.body["step"] == 1
    assert server.adapters["nao_a"].performed == [SPEAK, SPEAK]  # the first command and step 0 of the last


def test_nao_client_revalidates_even_a_correctly_signed_action(cfg, make_server, make_client):
    server = make_server(cfg)
    client = make_client(cfg, server.endpoint)
    # pitch 0.5 is allowed at yaw 0 but not at yaw 1.5 (NAOqi's head coupling); signed anyway
    bad = {"name": "head", "params": {"yaw_rad": 1.5, "pitch_rad": 0.5, "duration_s": 1.0}}
    reply = client.command("nao_a", [(bad, approve(cfg, "nao_a", bad))], ttl_s=5.0)
    assert reply.type == "rejected" and reply.body["reason"] == "validation_failed"
    assert "head_coupling" in reply.body["reasons"]
    assert server.adapters["nao_a"].started == []


def test_guard_model_follows_the_robot_so_state_dependent_checks_hold(cfg, make_server, make_client):
    server = make_server(cfg)
    client = make_client(cfg, server.endpoint)
    # backwards, away from the user: from x = 0 to x = -2 in a 6 m room (walls at -3)
    walk = {"name": "walk_to", "params": {"x_m": -2.0, "y_m": 0.0, "theta_rad": 0.0}}
    first = client.command("nao_a", [(walk, approve(cfg, "nao_a", walk))], ttl_s=5.0)
    assert first.type == "done", first.body
    # another 2 m from x = -2 leaves the room: refused because the guard's model moved too
    second = client.command("nao_a", [(walk, approve(cfg, "nao_a", walk))], ttl_s=5.0)
    assert second.type == "rejected" and "out_of_room" in second.body["reasons"]
    assert server.adapters["nao_a"].performed == [walk]


def test_clock_skew_and_unknown_robot_are_rejected(cfg, make_server, make_client):
    server = make_server(cfg)
    client = make_client(cfg, server.endpoint)
    body = protocol.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0, now=time.time() + 60)
    skew = client.request(body, protocol.FINAL_TYPES, 3.0)
    assert skew.body["reason"] == "clock_skew" and "NTP" in skew.body["detail"]
    other = client.command("nao_z", [(SPEAK, approve(cfg, "nao_z", SPEAK))], ttl_s=5.0)
    assert other.body["reason"] == "unknown_robot" and "nao_a, nao_b" in other.body["detail"]


def test_multi_step_command_reports_progress_and_runs_in_order(cfg, make_server, make_client):
    server = make_server(cfg)
    client = make_client(cfg, server.endpoint)
    nod = {"name": "gesture", "params": {"name": "nod"}}
    seen: list[str] = []
    steps = [(a, approve(cfg, "nao_a", a)) for a in (SPEAK, HEAD, nod)]
    reply = client.command("nao_a", steps, ttl_s=5.0, on_reply=lambda m: seen.append(m.type))
    assert reply.type == "done" and len(reply.body["results"]) == 3
    assert seen.count("progress") >= 3
    assert server.adapters["nao_a"].performed == [SPEAK, HEAD, nod]


# -- stop, heartbeats, watchdog, events, frames ----------------------------------------------------


def test_stop_halts_the_running_command_and_cancels_the_queue(cfg, make_server, make_client):
    walk = {"name": "walk_to", "params": {"x_m": 0.1, "y_m": 0.0, "theta_rad": 0.0}}
    adapters = {r: RecordingAdapter(r, {"walk_to": 3.0}) for r in ("nao_a", "nao_b")}
    server = make_server(cfg, adapters)
    client = make_client(cfg, server.endpoint)
    replies: list = []
    threads = [
        threading.Thread(
            target=lambda: replies.append(
                client.command("nao_a", [(walk, approve(cfg, "nao_a", walk))], ttl_s=5.0)
            )
        )
        for _ in range(3)
    ]
    for t in threads:
        t.start()
    assert wait_for(lambda: len(adapters["nao_a"].started) == 1 and server.workers["nao_a"].jobs.qsize() == 2)
    t0 = time.monotonic()
    assert client.stop("*").type == "stopped"
    for t in threads:
        t.join(5)
    assert time.monotonic() - t0 < 1.0
    assert sorted(r.body["reason"] for r in replies) == ["stopped"] * 3
    assert adapters["nao_a"].performed == [] and len(adapters["nao_a"].started) == 1


def test_heartbeats_both_ways_and_watchdog_after_controller_leaves(cfg, make_server, make_client):
    server = make_server(cfg, watchdog_ms=400)
    client = make_client(cfg, server.endpoint)
    assert client.wait_connected(5.0)
    assert wait_for(lambda: server.last_controller > 0)
    time.sleep(0.6)  # heartbeats keep the watchdog quiet
    assert server.watchdog_trips == 0
    client.close()
    t0 = time.monotonic()
    assert wait_for(lambda: server.watchdog_trips == 1, 3.0)
    # the watchdog bound, plus slack for a loaded 2-core CI machine
    assert time.monotonic() - t0 < 0.4 + 0.5
    assert wait_for(
        lambda: server.adapters["nao_a"].stops != [] and server.adapters["nao_b"].stops != [], 1.0
    )


def test_robot_events_reach_the_controller_and_a_fall_stops_that_robot(cfg, make_server, make_client):
    server = make_server(cfg)
    client = make_client(cfg, server.endpoint)
    assert client.wait_connected(5.0)
    server.adapters["nao_b"].pending_events.append(RobotEvent("fall", {}))
    server.adapters["nao_a"].pending_events.append(RobotEvent("battery", {"charge": 0.18}))
    got: list = []
    assert wait_for(lambda: got.extend(client.events()) or len(got) >= 2, 3.0)
    assert {(m.body["robot"], m.body["event"]) for m in got} == {("nao_b", "fall"), ("nao_a", "battery")}
    assert wait_for(lambda: len(server.adapters["nao_b"].stops) == 1, 1.0)
    assert server.adapters["nao_a"].stops == []


def test_camera_frame_travels_back_as_rgb_bytes(cfg, make_server, make_client):
    server = make_server(cfg)
    client = make_client(cfg, server.endpoint)
    reply = client.frame("nao_a", "top")
    assert reply.type == "frame" and (reply.body["width"], reply.body["height"]) == (8, 6)
    assert reply.blob == server.adapters["nao_a"].frame("top").rgb


def test_flood_of_ten_thousand_commands_keeps_memory_bounded(cfg, make_server):
    import resource

    server = make_server(cfg, reply_cache=256, queue_depth=8, command_ttl_ms=60_000)
    ctx = zmq.Context()
    sock = raw_dealer(cfg, server.endpoint, ctx)
    n = 10_000
    approvals = [approve(cfg, "nao_a", SPEAK, ttl_s=120) for _ in range(n)]
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    finals = busy = sent = 0
    peak_cache = peak_queue = 0
    end = time.monotonic() + 90
    try:
        while (finals + busy < n) and time.monotonic() < end:
            for _ in range(min(100, n - sent)):
                body = protocol.command(
                    "nao_a", [(SPEAK, approvals[sent])], ttl_s=60.0, msg_id=f"flood-{sent}"
                )
                try:
                    sock.send_multipart(protocol.encode(body), zmq.NOBLOCK)
                except zmq.Again:
                    break  # nao_client is behind: read its replies first (backpressure, not loss)
                sent += 1
            while sock.poll(1):
                kind = json.loads(sock.recv_multipart()[0])
                if kind["type"] == "done":
                    finals += 1
                elif kind["type"] == "rejected":
                    assert kind["reason"] == "busy", kind
                    busy += 1
            peak_cache = max(peak_cache, len(server.cache))
            peak_queue = max(peak_queue, server.workers["nao_a"].jobs.qsize())
    finally:
        sock.close(0)
        ctx.term()
    rss_growth_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before) / 1024
    assert finals + busy == n, (sent, finals, busy, server.dropped)
    assert peak_cache <= 256 and peak_queue <= 8, (peak_cache, peak_queue)
    assert len(server.adapters["nao_a"].performed) == finals, (
        len(server.adapters["nao_a"].performed),
        finals,
    )
    assert rss_growth_mb < 64, rss_growth_mb


def test_cli_status_and_emergency_stop(cfg, make_server, tmp_path, capsys):
    from m2hri_edge.cli import main as m2hri

    server = make_server(cfg)
    config = tmp_path / "lab.toml"
    traits = "openness = 3, conscientiousness = 3, extraversion = 3, agreeableness = 3, neuroticism = 3"
    config.write_text(
        f"[[agents]]\nname = 'A'\nrobot_id = 'nao_a'\npersonality = {{{traits}}}\n"
        f"[bridge]\nendpoint = '{server.endpoint}'\nkeys_dir = '{cfg.bridge.keys_dir}'\n"
        "timeout_ms = 300\nretries = 1\n"
    )
    assert m2hri(["bridge", "status", "--config", str(config)]) == 0
    out = capsys.readouterr().out
    assert "nao_client answers" in out and "ms from ours" in out
    assert m2hri(["bridge", "stop", "--config", str(config)]) == 0
    # each robot's worker applies the stop; on an oversubscribed machine the second one can lag the reply
    assert wait_for(lambda: bool(server.adapters["nao_a"].stops and server.adapters["nao_b"].stops), 5.0)
    server.close()
    assert m2hri(["bridge", "status", "--config", str(config), "--timeout-s", "1"]) == 1
    assert "NOT reachable" in capsys.readouterr().out


def test_controller_refuses_to_start_with_a_readable_secret(cfg, make_client):
    import os

    from m2hri_edge.bridge.client import BridgeClient
    from m2hri_wire.security import SecurityError

    os.chmod(keys.secret_path(cfg.bridge.keys_dir, "controller"), 0o640)
    with pytest.raises(SecurityError, match="bridge client refuses to start: .*mode 0640"):
        BridgeClient("tcp://127.0.0.1:5757", KeySettings.from_config(cfg.bridge))
    with pytest.raises(SecurityError, match="not a ZMQ endpoint"):
        BridgeClient("192.168.1.20:5757", KeySettings.from_config(cfg.bridge))


def test_one_nao_client_per_robot_routes_each_agent_to_its_own(cfg, make_server):
    from m2hri_edge.bridge.executor import BridgeExecutor
    from m2hri_edge.types import Action
    from m2hri_wire.keys import load_approval_key
    from nao_client.guard import Guard

    servers = {}
    for rid in ("nao_a", "nao_b"):
        guard = Guard.from_config(cfg, [rid], load_approval_key(cfg.bridge.keys_dir))
        servers[rid] = make_server(cfg, {rid: RecordingAdapter(rid)}, guard)
    routed = cfg.with_overrides(
        bridge={"endpoints": {rid: s.endpoint for rid, s in servers.items()}, "endpoint": "tcp://127.0.0.1:1"}
    )
    executor = BridgeExecutor(routed)
    try:
        for agent, rid in (("Agent0", "nao_a"), ("Agent1", "nao_b")):
            result = executor.execute_approved(agent, Action(**SPEAK), approve(cfg, rid, SPEAK))
            assert result.ok, result.detail
    finally:
        executor.close()
    assert servers["nao_a"].adapters["nao_a"].performed == [SPEAK]
    assert servers["nao_b"].adapters["nao_b"].performed == [SPEAK]


def test_live_server_survives_malformed_and_oversized_frames_from_an_allowed_peer(
    cfg, make_server, make_client
):
    import random

    server = make_server(cfg, max_message_bytes=4096)
    ctx = zmq.Context()
    sock = raw_dealer(cfg, server.endpoint, ctx)
    sock.sndtimeo = 2000
    rng = random.Random(5)
    valid = protocol.encode(protocol.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0))[0]
    errors = 0
    try:
        for i in range(3000):
            if i % 3 == 0:
                junk = bytearray(valid)
                for _ in range(3):
                    junk[rng.randrange(len(junk))] = rng.randrange(256)
                sock.send_multipart([bytes(junk)])
            elif i % 3 == 1:
                sock.send_multipart(
                    [bytes(rng.randrange(256) for _ in range(rng.randint(0, 64)))] * rng.randint(1, 4)
                )
            else:
                sock.send_multipart(
                    [b'{"v": 1, "type": "heartbeat", "id": "h", "x": ' + b"1" * rng.randint(1, 30) + b"}"]
                )
            while sock.poll(0):
                errors += json.loads(sock.recv_multipart()[0])["type"] == "error"
        # an oversized frame makes libzmq drop the connection; the DEALER reconnects by itself
        sock.send_multipart([b"x" * 10_000])
    finally:
        sock.close(0)
        ctx.term()
    assert errors > 0  # peers that spoke the protocol were told what was wrong
    # a mutation that only touched a timestamp is still the one approved command, run at most once
    assert server.adapters["nao_a"].performed in ([], [SPEAK])
    client = make_client(cfg, server.endpoint)
    assert client.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=5.0).type == "done"


def test_approval_that_expires_while_queued_is_refused_at_execution(cfg, make_server, make_client):
    walk = {"name": "walk_to", "params": {"x_m": -0.1, "y_m": 0.0, "theta_rad": 0.0}}
    adapters = {r: RecordingAdapter(r, {"walk_to": 0.6}) for r in ("nao_a", "nao_b")}
    server = make_server(cfg, adapters)
    client = make_client(cfg, server.endpoint)
    t = threading.Thread(
        target=client.command, args=("nao_a", [(walk, approve(cfg, "nao_a", walk))]), kwargs={"ttl_s": 5.0}
    )
    t.start()
    assert wait_for(lambda: len(adapters["nao_a"].started) == 1)
    late = client.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK, ttl_s=0.3))], ttl_s=5.0)
    t.join(5)
    assert late.type == "rejected" and late.body["reason"] == "approval_invalid"
    assert "expired" in late.body["detail"]
    assert adapters["nao_a"].performed == [walk]


def test_nao_client_sends_its_own_heartbeats_to_a_controller_it_heard(cfg, make_server):
    server = make_server(cfg)  # heartbeat_ms = 100
    ctx = zmq.Context()
    sock = raw_dealer(cfg, server.endpoint, ctx)
    try:
        sock.send_multipart(protocol.encode(protocol.message("heartbeat", "ping-1")))
        beats = []
        end = time.monotonic() + 2.0
        while time.monotonic() < end and len(beats) < 4:
            if sock.poll(50):
                body = json.loads(sock.recv_multipart()[0])
                if body["type"] == "heartbeat" and body["id"] != "ping-1":
                    beats.append(time.monotonic())
    finally:
        sock.close(0)
        ctx.term()
    assert len(beats) == 4  # unsolicited, about every heartbeat_ms, without further pings
    assert beats[-1] - beats[0] < 3 * 0.1 + 0.3
