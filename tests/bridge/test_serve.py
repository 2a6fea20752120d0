"""``m2hri bridge serve`` is nao_client itself: the same process serves, and SIGTERM ends it cleanly."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

from m2hri_edge.bridge.testing import lab_config
from nao_client.testing import child_env

REPO = Path(__file__).resolve().parents[2]
SERVE = [sys.executable, "-m", "m2hri_edge.cli", "bridge", "serve"]


def test_bridge_serve_becomes_nao_client_and_stops_on_sigterm(tmp_path: Path) -> None:
    cfg = lab_config(tmp_path, robots=("nao_a",))
    config = tmp_path / "lab.toml"
    config.write_text(
        "[[agents]]\nname = 'A'\nrobot_id = 'nao_a'\n"
        "personality = {openness = 3, conscientiousness = 3, extraversion = 3, agreeableness = 3, "
        "neuroticism = 3}\n"
        f"[bridge]\nendpoint = 'tcp://127.0.0.1:0'\nkeys_dir = '{cfg.bridge.keys_dir}'\n"
        f"state_dir = '{tmp_path / 'state'}'\nadapter = 'recording'\n",
        encoding="utf-8",
    )
    proc = subprocess.Popen(
        [*SERVE, "--config", str(config), "--robots", "nao_a"],
        cwd=REPO, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None
        ready = proc.stdout.readline()
        assert ready.startswith("NAO_CLIENT_READY tcp://127.0.0.1:") and "robots=nao_a" in ready, ready
        # the process m2hri started is the server (exec, no parent in between to forward signals)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def test_bridge_serve_passes_nao_clients_own_options_and_errors(tmp_path: Path) -> None:
    run = subprocess.run(
        [*SERVE, "--help"],
        cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=60,
    )
    assert run.returncode == 0 and run.stdout.startswith("usage: nao_client"), run.stdout
    run = subprocess.run(
        [*SERVE, "--config", str(tmp_path / "missing.toml")],
        cwd=REPO, env=child_env(), capture_output=True, text=True, timeout=60,
    )
    assert run.returncode == 2 and "missing.toml: cannot read config" in run.stderr, run.stderr
