"""The watchdog is per controller: motion halts when the controller that started it goes silent."""

from __future__ import annotations

import json
import threading
import time

import zmq

from m2hri_edge.bridge.testing import approve
from m2hri_wire import protocol
from nao_client.adapters.recording import RecordingAdapter
from nao_client.testing import wait_for
from nao_client.watchdog import Watchdog
from tests.bridge.test_link import raw_dealer

WALK = {"name": "walk_to", "params": {"x_m": 0.1, "y_m": 0.0, "theta_rad": 0.0}}


def test_frozen_controller_halts_its_walk_while_another_controller_keeps_talking(
    cfg, make_server, make_client
):
    watchdog_ms = 400
    adapters = {
        "nao_a": RecordingAdapter("nao_a", {"walk_to": 3.0}),
        "nao_b": RecordingAdapter("nao_b", {"walk_to": 1.5}),
    }
    server = make_server(cfg, adapters, watchdog_ms=watchdog_ms)
    # B: a live controller (heartbeats every 100 ms) that walks the other robot
    b = make_client(cfg, server.endpoint)
    assert b.wait_connected(5.0)
    out: dict = {}
    tb = threading.Thread(
        target=lambda: out.update(b=b.command("nao_b", [(WALK, approve(cfg, "nao_b", WALK))], ttl_s=5.0))
    )
    ctx = zmq.Context()
    a = raw_dealer(cfg, server.endpoint, ctx)  # A: real CURVE, sends one command, then freezes
    try:
        tb.start()
        a.send_multipart(
            protocol.encode(protocol.command("nao_a", [(WALK, approve(cfg, "nao_a", WALK))], ttl_s=5.0))
        )
        assert wait_for(lambda: len(adapters["nao_a"].started) == 1, 5.0)
        a_silent_since = time.monotonic()
        # a third controller comes and goes (a status query) while A is frozen
        with make_client(cfg, server.endpoint) as status:
            assert status.wait_connected(2.0)
        assert wait_for(lambda: adapters["nao_a"].stops != [], 3.0)
        halted_after = adapters["nao_a"].stops[0] - a_silent_since
        tb.join(5)
        replies = []
        while a.poll(100):
            replies.append(json.loads(a.recv_multipart()[0])["type"])
    finally:
        a.close(0)
        ctx.term()
    # the bound plus the loop tick, with slack for a loaded 2-core machine
    assert halted_after <= watchdog_ms / 1000 + 0.5, halted_after
    assert adapters["nao_a"].performed == []
    assert "rejected" in replies  # A's walk ended as stopped, not done
    # B kept talking: its walk on the other robot ran to the end, untouched
    assert out["b"].type == "done" and adapters["nao_b"].performed == [WALK]
    assert adapters["nao_b"].stops == []


def test_live_controller_keeps_its_walk_when_another_one_goes_silent(cfg, make_server, make_client):
    adapters = {r: RecordingAdapter(r, {"walk_to": 1.2}) for r in ("nao_a", "nao_b")}
    server = make_server(cfg, adapters, watchdog_ms=300)
    a = make_client(cfg, server.endpoint)
    out: dict = {}
    ta = threading.Thread(
        target=lambda: out.update(a=a.command("nao_a", [(WALK, approve(cfg, "nao_a", WALK))], ttl_s=5.0))
    )
    ta.start()
    assert wait_for(lambda: len(adapters["nao_a"].started) == 1, 5.0)
    ctx = zmq.Context()
    idle = raw_dealer(cfg, server.endpoint, ctx)  # says hello once, then nothing
    try:
        idle.send_multipart(protocol.encode(protocol.message("heartbeat", "hello")))
        ta.join(5)
    finally:
        idle.close(0)
        ctx.term()
    assert out["a"].type == "done" and adapters["nao_a"].performed == [WALK]
    assert adapters["nao_a"].stops == [] and server.watchdog_trips == 0


# -- the bookkeeping, on a fake clock ---------------------------------------------------------------


def test_watchdog_trips_only_the_silent_controllers_robots_once():
    w = Watchdog(1.0)
    w.heard(b"A", 0.0)
    w.motion_started(b"A", "a1", "nao_a")
    w.heard(b"B", 0.0)
    w.motion_started(b"B", "b1", "nao_b")
    for t in (0.5, 0.9, 1.4, 1.9):
        w.heard(b"B", t)
    assert w.expired(0.9) == []
    trips = w.expired(1.01)
    assert [t.robots for t in trips] == [("nao_a",)]
    assert w.expired(1.5) == []  # once per silence
    w.motion_ended("b1")
    assert w.expired(2.5) == [] and w.in_flight(b"B") == []


def test_finished_motion_needs_no_watching_and_silence_of_everyone_stops_all_once():
    w = Watchdog(1.0)
    w.heard(b"A", 0.0)
    w.motion_started(b"A", "a1", "nao_a")
    w.motion_ended("a1")
    w.heard(b"B", 2.0)
    assert w.expired(2.5) == []  # A is silent but moves nothing
    trips = w.expired(3.2)
    assert [t.robots for t in trips] == [None]
    assert w.expired(9.0) == []
    w.heard(b"B", 10.0)  # re-armed by the next message
    assert [t.robots for t in w.expired(11.5)] == [None]


def test_watchdog_memory_stays_bounded_under_many_idle_controllers_and_keeps_the_busy_one():
    w = Watchdog(1.0, max_idle=64)
    w.heard(b"busy", 0.0)
    w.motion_started(b"busy", "c", "nao_a")
    for i in range(5000):
        w.heard(f"idle-{i}".encode(), 0.5)
    assert len(w._seen) <= 65 and b"busy" in w._seen
    assert [t.robots for t in w.expired(1.2)] == [("nao_a",)]
