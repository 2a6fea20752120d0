"""The nao_client a run starts ends with that run: after a failed start, on SIGTERM, and on SIGKILL.

Issue 25 (D12): a start that failed after the bridge opened left nao_client running, reparented to
init and holding its port. Children are found by an environment tag and checked by pid.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
import yaml

from tests.core.cli_runs import REPO, base_config, base_scenario, mutated, to_toml

pytest.importorskip("zmq")
pytest.importorskip("pybullet")

BRIDGE = {"execution.executor": "bridge", "bridge.spawn_client": True, "bridge.adapter": "recording"}


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _tagged_clients(tag: str) -> list[int]:
    """Pids of live nao_client processes whose environment carries ``tag``."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            env = (proc / "environ").read_bytes()
            cmd = (proc / "cmdline").read_bytes()
        except OSError:
            continue
        if (
            f"M2HRI_TEST_TAG={tag}".encode() in env.split(b"\0")
            and b"\0-m\0nao_client\0" in cmd
            and _alive(int(proc.name))
        ):
            found.append(int(proc.name))
    return found


def _wait(predicate, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


@pytest.fixture
def tag():
    """A tag for the children of one test; any survivor is killed (by pid) after the test."""
    value = uuid.uuid4().hex
    yield value
    for pid in _tagged_clients(value):
        os.kill(pid, signal.SIGKILL)


def _start(tmp_path: Path, tag: str, *extra: str, **changes) -> subprocess.Popen:
    config = tmp_path / "c.toml"
    config.write_text(to_toml(mutated(base_config(tmp_path), {**BRIDGE, **changes})))
    env = {**os.environ, "PYTHONPATH": str(REPO), "M2HRI_TEST_TAG": tag}
    return subprocess.Popen([sys.executable, "-m", "m2hri_edge.cli", "run", "--config", str(config), *extra],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=REPO)


def _read_stderr(process: subprocess.Popen) -> list[str]:
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(process.stderr.readline, "")), daemon=True).start()
    return lines


def test_a_start_that_fails_after_the_bridge_opened_leaves_no_nao_client(tmp_path, monkeypatch):
    from m2hri_edge.backends.fakes import HashEmbedder, ReplayChat
    from m2hri_edge.bridge import local
    from m2hri_edge.config import config_from_dict
    from m2hri_edge.planning.actions import ActionLibrary
    from m2hri_edge.session import Components
    from m2hri_edge.session_cli import open_runtime

    spawned = []
    real_spawn = local.spawn_local_client
    monkeypatch.setattr(
        local, "spawn_local_client", lambda *a, **k: spawned.append(real_spawn(*a, **k)) or spawned[-1]
    )
    data = mutated(base_config(tmp_path), {**BRIDGE, "coordinator.weights_file": str(tmp_path / "none.toml")})
    cfg = config_from_dict(data, "test")
    components = Components(
        ReplayChat(default='{"actions": []}'), HashEmbedder(), ActionLibrary.from_twin(240)
    )
    try:
        with pytest.raises(ValueError, match="none.toml"):
            open_runtime(cfg, tmp_path / "t.jsonl", echo=None, components=components)
        assert len(spawned) == 1
        assert spawned[0].process.poll() is not None, "nao_client outlived the failed start"
    finally:
        for handle in spawned:
            if handle.process.poll() is None:
                handle.process.kill()
                handle.process.wait(5)


def test_a_run_that_cannot_open_memory_exits_2_and_stops_its_nao_client(tmp_path, tag):
    from m2hri_edge.memory.folders import agent_dir

    data_dir = tmp_path / "memory"
    folder = agent_dir(data_dir, "Nova")
    folder.mkdir(parents=True)
    lock = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o600)
    fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)  # another session holds Nova's store
    try:
        scenario = tmp_path / "s.yaml"
        scenario.write_text(yaml.safe_dump(base_scenario()))
        process = _start(tmp_path, tag, "--script", str(scenario), **{"memory.long_term": True})
        _, err = process.communicate(timeout=60)
    finally:
        os.close(lock)
    assert process.returncode == 2, err
    assert "Traceback" not in err and "c.toml" in err, err
    assert _wait(lambda: not _tagged_clients(tag), 5), "nao_client survived the failed start"


@pytest.mark.parametrize("sig, code, when", [
    (signal.SIGTERM, 128 + signal.SIGTERM, "talking"),
    (signal.SIGTERM, 128 + signal.SIGTERM, "starting"),
    (signal.SIGKILL, -signal.SIGKILL, "talking"),
])
def test_nao_client_ends_with_the_run(tmp_path, tag, sig, code, when):
    process = _start(tmp_path, tag)
    lines = _read_stderr(process)
    try:
        if when == "talking":
            assert _wait(lambda: any("Talking with" in line for line in lines), 60), lines
        assert _wait(lambda: len(_tagged_clients(tag)) == 1, 60), lines
        child = _tagged_clients(tag)[0]
        process.send_signal(sig)
        assert process.wait(15) == code, lines
        assert _wait(lambda: not _alive(child), 5), f"nao_client {child} outlived the run ({sig!r}, {when})"
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(5)
