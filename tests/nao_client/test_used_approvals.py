"""A used approval stays used across nao_client restarts, until it expires; the file stays bounded."""

from __future__ import annotations

import hashlib

from m2hri_edge.bridge.testing import approve, lab_config
from m2hri_wire.keys import load_approval_key
from nao_client.adapters.recording import RecordingAdapter
from nao_client.guard import Guard
from nao_client.server import NaoClientServer, ServerSettings
from nao_client.used_approvals import UsedApprovals

SPEAK = {"name": "speak", "params": {"text": "once only"}}


def mac(i: int) -> str:
    return hashlib.sha256(str(i).encode()).hexdigest()


class Clock:
    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_used_macs_survive_a_reopen_until_they_expire(tmp_path):
    path, clock = tmp_path / "used.log", Clock()
    used = UsedApprovals(path, clock)
    assert used.consume(mac(1), 1030.0) and used.consume(mac(2), 1005.0)
    assert not used.consume(mac(1), 1030.0)  # a replay
    used.close()
    with path.open("a") as f:
        f.write(f"used {mac(3)} 10")  # a write cut off by a kill: ignored
    clock.t = 1010.0
    again = UsedApprovals(path, clock)
    assert mac(1) in again and mac(2) not in again and mac(3) not in again
    assert not again.consume(mac(1), 1030.0)
    assert len(path.read_text().splitlines()) == 1  # the expired one was pruned on reopen
    again.close()


def test_used_approval_file_stays_bounded_while_approvals_expire(tmp_path):
    path, clock = tmp_path / "used.log", Clock()
    used = UsedApprovals(path, clock)
    for i in range(20_000):
        clock.t += 0.01
        assert used.consume(mac(i), clock.t + 30.0)  # 30 s approvals, 100 a second
    used.close()
    assert len(used) <= 3001
    assert len(path.read_text().splitlines()) <= 2 * 3001 + 1024
    reopened = UsedApprovals(path, clock)
    assert mac(19_999) in reopened and mac(0) not in reopened
    reopened.close()


def _server(cfg):
    guard = Guard.from_config(cfg, ["nao_a", "nao_b"], load_approval_key(cfg.bridge.keys_dir))
    adapters = {r: RecordingAdapter(r) for r in ("nao_a", "nao_b")}
    return NaoClientServer(ServerSettings.from_config(cfg.bridge), adapters, guard).start()


def test_an_approval_used_before_a_restart_is_refused_after_it(tmp_path):
    from m2hri_edge.bridge.client import BridgeClient
    from m2hri_wire.security import KeySettings

    cfg = lab_config(tmp_path)
    approval = approve(cfg, "nao_a", SPEAK, ttl_s=60.0)
    runs, performed = [], []
    for _ in range(2):  # the same state_dir: the same journal and record of used approvals
        server = _server(cfg)
        client = BridgeClient(
            server.endpoint, KeySettings.from_config(cfg.bridge), timeout_ms=300, heartbeat_ms=100
        )
        try:
            runs.append(client.command("nao_a", [(SPEAK, approval)], ttl_s=5.0))  # a new command id each time
            performed.append(server.adapters["nao_a"].performed)
        finally:
            client.close()
            server.close()
            server.guard.close()
    assert runs[0].type == "done" and performed == [[SPEAK], []]
    assert runs[1].type == "rejected" and runs[1].body["reason"] == "approval_invalid"
    assert "reused" in runs[1].body["detail"]
