"""Twin-only mode: start nao_client (twin adapter) as a subprocess on loopback.

``m2hri run`` uses :func:`spawn_local_client` when ``bridge.spawn_client`` is true, then talks to it
through :class:`m2hri_edge.bridge.executor.BridgeExecutor` exactly as it would to the lab's
nao_client, so a scripted conversation crosses the whole chain: planner, twin validation,
encrypted bridge, nao_client's guard, twin.
"""

from __future__ import annotations

import dataclasses
import json
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from m2hri_wire import keys
from m2hri_wire.protocol import READY_PREFIX
from m2hri_wire.security import KeySettings, SecurityError, check_local_endpoint


def ensure_local_keys(cfg: Any) -> None:
    """Creates the controller/nao_client key pairs, the allow-list entry and the approval key if missing.

    Only for one machine (twin-only mode): on a lab network, keys are made and exchanged by hand
    (docs/DEPLOY-NAO-LAB.md).
    """
    s = KeySettings.from_config(cfg.bridge)
    for name in (s.client_key, s.server_key):
        if not keys.secret_path(s.keys_dir, name).exists():
            keys.generate(s.keys_dir, name)
    if not any(s.allow_path.glob("*.key")):
        keys.authorize(keys.public_path(s.keys_dir, s.client_key), s.allow_path)
    if not keys.approval_key_path(s.keys_dir).exists():
        keys.write_approval_key(s.keys_dir)


def nao_client_command(*args: str) -> list[str]:
    """The command line that runs nao_client (``python -m nao_client ARGS``) with this interpreter."""
    return [sys.executable, "-m", "nao_client", *args]


def nao_client_env() -> dict[str, str]:
    """This environment, with the packages this process runs from importable by a nao_client child."""
    env = dict(os.environ)
    # installed or run from a checkout, the child imports the same nao_client, m2hri_wire and twin
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    return env


def _plain_config(cfg: Any) -> dict[str, Any]:
    data = dataclasses.asdict(cfg)
    data.pop("source", None)
    return data


class LocalClient:
    """A running local nao_client process. ``cfg`` is the config with the endpoint it really bound."""

    def __init__(self, process: subprocess.Popen[str], cfg: Any, config_file: Path, log_path: Path) -> None:
        self.process = process
        self.cfg = cfg
        self._config_file = config_file
        # nao_client's stderr (warnings, refused keys, watchdog trips)
        self.log_path = log_path

    @property
    def pid(self) -> int:
        return self.process.pid

    @property
    def endpoint(self) -> str:
        return str(self.cfg.bridge.endpoint)

    def stop(self, timeout_s: float = 3.0) -> int:
        """SIGTERM (nao_client stops all motion and exits), then SIGKILL if it overstays; its exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout_s)
        if self.process.stdout is not None:
            self.process.stdout.close()
        self._config_file.unlink(missing_ok=True)
        if self.process.returncode == 0:
            self.log_path.unlink(missing_ok=True)  # kept after a failure, for the post-mortem
        return int(self.process.returncode)

    def __enter__(self) -> LocalClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def spawn_local_client(
    cfg: Any, *, adapter: str = "twin", extra_args: tuple[str, ...] = (), ready_timeout_s: float = 60.0
) -> LocalClient:
    """Starts ``python -m nao_client`` on loopback and waits until it serves.

    The child binds ``bridge.endpoint`` (port 0 picks a free port); the returned handle's ``cfg``
    has the endpoint it really bound, to pass to ``BridgeExecutor(handle.cfg)``.

    Raises:
        SecurityError: the endpoint is not loopback.
        RuntimeError: nao_client exited or did not become ready in time (its stderr is quoted).
    """
    endpoint = cfg.bridge.bind or cfg.bridge.endpoint
    check_local_endpoint(endpoint, "bridge.bind" if cfg.bridge.bind else "bridge.endpoint")
    if not cfg.bridge.insecure:
        ensure_local_keys(cfg)
    fd, name = tempfile.mkstemp(prefix="m2hri_nao_client_", suffix=".json")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        json.dump(_plain_config(cfg.with_overrides(bridge={"bind": endpoint})), f)
    cmd = nao_client_command(
        "--config-json", name, "--adapter", adapter, "--parent-pid", str(os.getpid()), *extra_args
    )
    if threading.current_thread() is threading.main_thread():
        # Linux sends the death signal when the *thread* that started the child ends, so only from main
        cmd.append("--parent-death-signal")
    log_path = Path(name).with_suffix(".log")
    # stderr to a file: a pipe nobody reads would fill up and block nao_client
    env = nao_client_env()
    with log_path.open("w", encoding="utf-8") as log_file:
        process = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=log_file, text=True, env=env
        )
    try:
        bound = _wait_ready(process, ready_timeout_s)
    except BaseException:  # Ctrl-C or SIGTERM while nao_client starts
        process.kill()
        process.wait(5)
        Path(name).unlink(missing_ok=True)
        raise
    if bound is None:
        process.kill()
        process.wait(5)
        Path(name).unlink(missing_ok=True)
        err = log_path.read_text(encoding="utf-8", errors="replace").strip()[-2000:]
        raise RuntimeError(f"nao_client did not start (exit {process.returncode}): {err}")
    return LocalClient(
        process, cfg.with_overrides(bridge={"endpoint": bound, "bind": ""}), Path(name), log_path
    )


def _wait_ready(process: subprocess.Popen[str], timeout_s: float) -> str | None:
    assert process.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(process.stdout, selectors.EVENT_READ)
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end:
            if not sel.select(max(0.0, end - time.monotonic())):
                break
            line = process.stdout.readline()
            if not line:
                return None  # exited
            if line.startswith(READY_PREFIX):
                return line[len(READY_PREFIX) :].split()[0]
    finally:
        sel.close()
    return None


__all__ = ["LocalClient", "SecurityError", "ensure_local_keys", "spawn_local_client"]
