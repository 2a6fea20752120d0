"""nao_client and the controller as separate processes:
restart mid-command, SIGTERM, a SIGSTOP'd controller."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from m2hri_edge.bridge.local import spawn_local_client
from m2hri_edge.bridge.testing import approve, lab_config
from nao_client.adapters.recording import RecordingAdapter
from nao_client.testing import child_env, free_port, wait_for

WALK = {"name": "walk_to", "params": {"x_m": -0.2, "y_m": 0.0, "theta_rad": 0.0}}


def records(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@pytest.fixture
def spawn(monkeypatch):
    """spawn_local_client with the repo importable in the child; stops every child at the end."""
    monkeypatch.setenv("PYTHONPATH", child_env()["PYTHONPATH"])
    handles = []

    def start(cfg, *extra: str):
        handle = spawn_local_client(cfg, adapter="recording", extra_args=extra, ready_timeout_s=60)
        handles.append(handle)
        return handle

    yield start
    for h in handles:
        if h.process.poll() is None:
            h.process.kill()
        h.stop(2.0)


def test_restart_mid_command_never_runs_it_twice(tmp_path, spawn, make_client):
    port = free_port()
    cfg = lab_config(
        tmp_path, endpoint=f"tcp://127.0.0.1:{port}", timeout_ms=200, retries=15, command_ttl_ms=10_000
    )
    log = tmp_path / "calls.jsonl"
    first = spawn(cfg, "--record", str(log), "--duration", "walk_to=5")
    client = make_client(cfg, first.endpoint)
    out: dict = {}
    t = threading.Thread(
        target=lambda: out.update(
            reply=client.command("nao_a", [(WALK, approve(cfg, "nao_a", WALK))], ttl_s=10.0)
        )
    )
    t.start()
    assert wait_for(lambda: any(r["kind"] == "start" for r in records(log)), 10)
    first.process.kill()  # SIGKILL: no clean shutdown, no reply
    first.process.wait(5)
    second = spawn(cfg, "--record", str(log), "--duration", "walk_to=5")
    t.join(15)
    assert not t.is_alive()
    reply = out["reply"]
    assert reply.type == "error" and reply.body["reason"] == "interrupted", reply.body
    starts = [r for r in records(log) if r["kind"] == "start"]
    assert len(starts) == 1  # the retry reached the new process and was not run again
    # the restarted nao_client serves new commands normally
    speak = {"name": "speak", "params": {"text": "back"}}
    assert client.command("nao_a", [(speak, approve(cfg, "nao_a", speak))], ttl_s=5.0).type == "done"
    assert second.process.poll() is None


def test_sigterm_stops_motion_and_exits_within_two_seconds(tmp_path, spawn, make_client):
    cfg = lab_config(tmp_path)
    log = tmp_path / "calls.jsonl"
    handle = spawn(cfg, "--record", str(log), "--duration", "walk_to=30")
    client = make_client(cfg, handle.endpoint, retries=5)
    assert client.wait_connected(10)
    threading.Thread(
        target=lambda: _ignore(client.command, "nao_a", [(WALK, approve(cfg, "nao_a", WALK))], ttl_s=5.0),
        daemon=True,
    ).start()
    assert wait_for(lambda: any(r["kind"] == "start" for r in records(log)), 10)
    t0 = time.monotonic()
    handle.process.send_signal(signal.SIGTERM)
    code = handle.process.wait(5)
    elapsed = time.monotonic() - t0
    assert code == 0 and elapsed < 2.0, elapsed
    kinds = [r["kind"] for r in records(log)]
    assert "stop" in kinds and "interrupted" in kinds and "done" not in kinds


def _ignore(fn, *args, **kw):
    try:
        fn(*args, **kw)
    except Exception:  # noqa: BLE001 - the server goes away on purpose
        pass


CONTROLLER = textwrap.dedent(
    """
    import sys
    from m2hri_edge.bridge.client import BridgeClient
    from m2hri_wire.security import KeySettings
    from m2hri_edge.bridge.testing import approve
    from m2hri_edge.config import config_from_dict
    import json
    cfg = config_from_dict(json.loads(open(sys.argv[1]).read()))
    client = BridgeClient(sys.argv[2], KeySettings.from_config(cfg.bridge), timeout_ms=300, heartbeat_ms=100)
    walk = {"name": "walk_to", "params": {"x_m": -0.2, "y_m": 0.0, "theta_rad": 0.0}}
    print("sending", flush=True)
    client.command("nao_a", [(walk, approve(cfg, "nao_a", walk))], ttl_s=5.0)
    """
)


def test_sigstopped_controller_makes_the_watchdog_halt_motion_within_its_bound(tmp_path, make_server):
    import dataclasses

    watchdog_ms = 500
    cfg = lab_config(tmp_path, watchdog_ms=watchdog_ms)
    adapters = {r: RecordingAdapter(r, {"walk_to": 30.0}) for r in ("nao_a", "nao_b")}
    server = make_server(cfg, adapters)
    cfg_file = tmp_path / "cfg.json"
    data = dataclasses.asdict(cfg)
    data.pop("source")
    cfg_file.write_text(json.dumps(data))
    script = tmp_path / "controller.py"
    script.write_text(CONTROLLER)
    proc = subprocess.Popen(
        [sys.executable, str(script), str(cfg_file), server.endpoint],
        env=child_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        assert wait_for(lambda: len(adapters["nao_a"].started) == 1, 30), proc.stderr
        time.sleep(3 * watchdog_ms / 1000)  # heartbeats keep the walk going while the controller lives
        assert adapters["nao_a"].stops == []
        os.kill(proc.pid, signal.SIGSTOP)
        t0 = time.monotonic()
        assert wait_for(lambda: adapters["nao_a"].stops != [], 5)
        halted_after = adapters["nao_a"].stops[0] - t0
        # silent for watchdog_ms (part of it may have passed before SIGSTOP) + the 50 ms loop tick,
        # with slack for a loaded 2-core CI machine
        assert halted_after <= watchdog_ms / 1000 + 0.25, halted_after
        # both robots are stopped in parallel; the other one's stop may land a moment later
        assert wait_for(lambda: adapters["nao_b"].stops != [], 1.0) and server.watchdog_trips == 1
        assert adapters["nao_a"].performed == []
    finally:
        os.kill(proc.pid, signal.SIGCONT)
        proc.kill()
        proc.wait(5)
        proc.stderr.close()


def test_an_approval_used_before_a_sigkill_is_refused_by_the_restarted_nao_client(
    tmp_path, spawn, make_client
):
    port = free_port()
    cfg = lab_config(tmp_path, endpoint=f"tcp://127.0.0.1:{port}")
    log = tmp_path / "calls.jsonl"
    speak = {"name": "speak", "params": {"text": "only once"}}
    approval = approve(cfg, "nao_a", speak, ttl_s=60.0)
    first = spawn(cfg, "--record", str(log))
    client = make_client(cfg, first.endpoint)
    assert client.command("nao_a", [(speak, approval)], ttl_s=5.0).type == "done"
    first.process.kill()  # no clean shutdown: only what was flushed survives
    first.process.wait(5)
    spawn(cfg, "--record", str(log))
    replay = client.command("nao_a", [(speak, approval)], ttl_s=5.0)  # a new command id, the same approval
    assert replay.type == "rejected" and replay.body["reason"] == "approval_invalid", replay.body
    assert "reused" in replay.body["detail"]
    assert [r["kind"] for r in records(log)].count("start") == 1
