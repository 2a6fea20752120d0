"""nao_client enforces its own command_ttl_ms: the controller's deadline is never trusted alone."""

from __future__ import annotations

import json
import time

import pytest
import zmq
from hypothesis import given, settings
from hypothesis import strategies as st

from m2hri_edge.bridge.testing import approve
from m2hri_wire import protocol
from nao_client.deadlines import refuse_late
from tests.bridge.test_link import raw_dealer

SPEAK = {"name": "speak", "params": {"text": "hello"}}
DAY_S = 86_400.0


@pytest.mark.parametrize(
    ("issued", "deadline", "reason"),
    [
        (0.0, 115 * DAY_S, "ttl_exceeded"),  # the probe: issued at the epoch, deadline 115 days out
        (-10.0, 1.0, "ttl_exceeded"),  # old, with a deadline stretched to keep it alive
        (-6.0, -1.0, "expired"),
        (-5.0, 0.0, None),  # at the very end of its ttl
        (60.0, 65.0, "clock_skew"),
        (1.5, 6.5, None),  # within the clock-skew allowance
        (0.0, 5.0 + 0.0005, None),  # float noise in issued + ttl
        (0.0, 5.01, "ttl_exceeded"),
    ],
)
def test_refuse_late_table(issued, deadline, reason):
    now = 1_700_000_000.0
    got = refuse_late(issued_at=now + issued, deadline=now + deadline, now=now, ttl_ms=5000, skew_ms=2000)
    assert (got[0] if got else None) == reason, got
    if reason == "ttl_exceeded":
        assert "bridge.command_ttl_ms = 5000 ms" in got[1]


@settings(max_examples=2000, deadline=None)
@given(
    issued=st.floats(-1e12, 1e12, allow_nan=False),
    span=st.floats(-1e9, 1e9, allow_nan=False),
    ttl_ms=st.integers(10, 600_000),
    skew_ms=st.integers(0, 600_000),
)
def test_nothing_accepted_starts_later_than_ttl_after_issue_or_too_far_ahead(issued, span, ttl_ms, skew_ms):
    now = 1_700_000_000.0
    if refuse_late(issued_at=issued, deadline=issued + span, now=now, ttl_ms=ttl_ms, skew_ms=skew_ms) is None:
        assert now - issued <= ttl_ms / 1000 + 0.002
        assert issued - now <= skew_ms / 1000


def _send(cfg, server, issued_at: float, deadline: float) -> dict:
    ctx = zmq.Context()
    sock = raw_dealer(cfg, server.endpoint, ctx)
    try:
        body = protocol.command("nao_a", [(SPEAK, approve(cfg, "nao_a", SPEAK))], ttl_s=1.0)
        body.update(issued_at=issued_at, deadline=deadline)
        sock.send_multipart(protocol.encode(body))
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            if sock.poll(50):
                reply = json.loads(sock.recv_multipart()[0])
                if reply["type"] in protocol.FINAL_TYPES:
                    return reply
        raise AssertionError("no final reply")
    finally:
        sock.close(0)
        ctx.term()


@pytest.mark.parametrize(
    ("issued_ago_s", "deadline_in_s", "reason"),
    [(None, 115 * DAY_S, "ttl_exceeded"), (10.0, 1.0, "ttl_exceeded"), (6.0, -1.0, "expired")],
)
def test_nao_client_refuses_a_command_older_than_its_own_ttl(
    cfg, make_server, issued_ago_s, deadline_in_s, reason
):
    server = make_server(cfg)  # command_ttl_ms = 5000 (the default)
    now = time.time()
    issued_at = 0.0 if issued_ago_s is None else now - issued_ago_s  # None: the epoch, as the probe sent
    reply = _send(cfg, server, issued_at, now + deadline_in_s)
    assert reply["type"] == "rejected" and reply["reason"] == reason, reply
    assert server.adapters["nao_a"].performed == [] and server.adapters["nao_a"].started == []


def test_a_command_within_the_ttl_still_runs(cfg, make_server):
    server = make_server(cfg, command_ttl_ms=2000)
    now = time.time()
    assert _send(cfg, server, now - 0.5, now + 1.5)["type"] == "done"
    assert _send(cfg, server, now, now + 2.5)["reason"] == "ttl_exceeded"
    assert server.adapters["nao_a"].performed == [SPEAK]
