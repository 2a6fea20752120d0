"""Fixtures for the bridge tests: real sockets on loopback, random ports, bounded waits everywhere."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from m2hri_edge.bridge.client import BridgeClient  # noqa: E402
from m2hri_edge.bridge.testing import lab_config  # noqa: E402
from m2hri_wire.security import KeySettings  # noqa: E402
from nao_client.adapters.recording import RecordingAdapter  # noqa: E402
from nao_client.guard import Guard  # noqa: E402
from nao_client.server import NaoClientServer, ServerSettings  # noqa: E402


@pytest.fixture
def cfg(tmp_path: Path):
    return lab_config(tmp_path)


@pytest.fixture
def make_server(tmp_path: Path) -> Iterator[Callable[..., NaoClientServer]]:
    """Starts a server on a random port with recording adapters (or the ones given)."""
    started: list[NaoClientServer] = []

    def make(cfg, adapters=None, guard=None, **overrides) -> NaoClientServer:
        robots = [a.robot_id for a in cfg.agents]
        adapters = adapters or {r: RecordingAdapter(r) for r in robots}
        guard = guard or Guard.from_config(cfg, robots, load_key(cfg))
        server = NaoClientServer(ServerSettings.from_config(cfg.bridge, **overrides), adapters, guard)
        started.append(server)
        return server.start()

    yield make
    for s in started:
        s.close()
        s.guard.close()


@pytest.fixture
def make_client() -> Iterator[Callable[..., BridgeClient]]:
    made: list[BridgeClient] = []

    def make(cfg, endpoint: str, **kw) -> BridgeClient:
        b = cfg.bridge
        opts = dict(timeout_ms=b.timeout_ms, retries=b.retries, heartbeat_ms=b.heartbeat_ms)
        opts.update(kw)
        keys = opts.pop("keys", None) or KeySettings.from_config(b)
        client = BridgeClient(endpoint, keys, **opts)
        made.append(client)
        return client

    yield make
    for c in made:
        c.close()


def load_key(cfg) -> bytes:
    from m2hri_wire.keys import load_approval_key

    return load_approval_key(cfg.bridge.keys_dir)
