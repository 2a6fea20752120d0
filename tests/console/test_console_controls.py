"""The operator controls through the console's HTTP API: pause / resume, scripted turns, the twin's images."""

from __future__ import annotations

import struct
import time
import zlib

import numpy as np

from m2hri_edge.console.hub import EventHub
from m2hri_edge.console.server import encode_png
from tests.console.conftest import wait_until
from tests.console.test_console_security import request


def _decode_png(data: bytes) -> np.ndarray:
    """Reads back what encode_png writes (8-bit RGB, filter 0 rows) to check it byte for byte."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, size = 8, b"", None
    while pos < len(data):
        (n,), tag = struct.unpack(">I", data[pos : pos + 4]), data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + n]
        assert struct.unpack(">I", data[pos + 8 + n : pos + 12 + n])[0] == zlib.crc32(tag + body) & 0xFFFFFFFF
        if tag == b"IHDR":
            size = struct.unpack(">II", body[:8])
        elif tag == b"IDAT":
            idat += body
        pos += 12 + n
    w, h = size
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + w * 3)
    assert not rows[:, 0].any()
    return rows[:, 1:].reshape(h, w, 3)


def test_png_encoding_round_trips():
    image = np.random.default_rng(0).integers(0, 256, (7, 5, 3), dtype=np.uint8)
    assert np.array_equal(_decode_png(encode_png(image)), image)


def test_the_twin_view_is_served_as_png(make_runtime):
    rt = make_runtime()
    status, _ = request(rt, "GET", "/twin/overview.png")
    assert status == 200
    overview = _decode_png(rt.server.twin.png("overview"))
    assert overview.shape == (360, 480, 3) and overview.std() > 10
    camera = _decode_png(rt.server.twin.png("Nova"))
    # through the bridge the camera is nao_client's twin, and matches the controller's own twin
    assert np.mean(np.abs(camera.astype(int) - rt.gate.head_camera("Nova").astype(int))) < 1.0
    status, reply = request(rt, "GET", "/twin/Nobody.png")
    assert status == 400 and "unknown view 'Nobody'" in reply["error"]


def test_pause_holds_user_turns_but_not_the_wizard(make_runtime):
    rt = make_runtime()
    good = {"X-Console-Token": rt.server.token}
    assert request(rt, "POST", "/api/pause", body={}, headers=good)[1]["paused"] is True
    assert request(rt, "POST", "/api/turn", body={"text": "Nova, are you there?"}, headers=good)[0] == 200
    request(rt, "POST", "/api/wizard", body={"agent": "Nova", "text": "One moment please."}, headers=good)
    wait_until(lambda: rt.nao.adapters["nao_a"].performed, what="the wizard's line while paused")
    time.sleep(0.3)
    assert rt.session.turn_index == 0 and rt.operator.status()["queued_turns"] == 1
    request(rt, "POST", "/api/resume", body={}, headers=good)
    wait_until(
        lambda: rt.session.turn_index == 1 and rt.operator.status()["busy"] is None, what="the held turn"
    )
    assert rt.records("user")[0]["text"] == "Nova, are you there?"
    controls = [r["control"] for r in rt.records("operator")]
    assert controls == ["pause", "wizard", "resume"]


def test_a_scenario_is_queued_turn_by_turn(make_runtime, tmp_path):
    from m2hri_edge.scenario import load_scenario

    rt = make_runtime()
    script = tmp_path / "two-users.yaml"
    script.write_text(
        "name: two-users\nsessions:\n"
        "  - user_id: alex\n    turns:\n      - say: Nova, good morning!\n        expect: [Nova]\n"
        "      - say: Orion, how are you?\n        expect: [Orion]\n"
        "  - user_id: sam\n    turns:\n      - say: Hello Orion.\n        expect: [Orion]\n",
        encoding="utf-8",
    )
    jobs = rt.operator.queue_script(load_scenario(script, set(rt.session.agents)))
    for job in jobs:
        job.wait(30.0)
    users = rt.records("user")
    assert [(u["user_id"], u["text"]) for u in users] == [
        ("alex", "Nova, good morning!"),
        ("alex", "Orion, how are you?"),
        ("sam", "Hello Orion."),
    ]
    assert [(e["expect"], e["ok"]) for e in rt.records("expectation")] == [
        (["Nova"], True),
        (["Orion"], True),
        (["Orion"], True),
    ]
    assert len(rt.records("session_start")) == 2  # the reset before sam's session


def test_a_slow_reader_loses_old_events_instead_of_blocking_the_session():
    hub = EventHub(history=5, queue_size=3)
    for i in range(4):
        hub.publish("status", {"i": i})
    late = hub.subscribe(after=2)  # replays only what it has not seen, from the kept history
    assert [late.get(0.1)[0] for _ in range(2)] == [3, 4]
    stalled = hub.subscribe()
    for i in range(10):
        hub.publish("status", {"i": i})  # returns at once although nobody reads
    assert [stalled.get(0.1)[2]["i"] for _ in range(3)] == [7, 8, 9]
    assert stalled.get(0.05) is None
    hub.close()
    assert late.closed


def test_nobody_answers_when_the_operator_says_so(make_runtime):
    rt = make_runtime()
    good = {"X-Console-Token": rt.server.token}
    request(rt, "POST", "/api/override", body={"agents": [], "once": False}, headers=good)
    for text in ("Nova, hello!", "Orion, are you there?"):
        request(rt, "POST", "/api/turn", body={"text": text}, headers=good)
    wait_until(lambda: len(rt.records("timing")) == 2, what="both turns")
    decisions = [r["decision"] for r in rt.records("decision")]
    assert [(d["selected"], d["rule"]) for d in decisions] == [([], "operator"), ([], "operator")]
    assert rt.nao.adapters["nao_a"].performed == [] and rt.nao.adapters["nao_b"].performed == []
    request(rt, "POST", "/api/override", body={"agents": None}, headers=good)
    request(rt, "POST", "/api/turn", body={"text": "Nova, now you."}, headers=good)
    wait_until(lambda: len(rt.records("timing")) == 3, what="the third turn")
    assert rt.records("decision")[2]["decision"]["selected"] == ["Nova"]


def test_forget_through_the_console_redacts_its_own_live_transcript_and_the_finished_ones(
    make_runtime, tmp_path
):
    import json as _json

    rt = make_runtime()
    rt.operator.runs_dir = tmp_path
    earlier = tmp_path / "20260101-000000" / "transcript.jsonl"
    earlier.parent.mkdir()
    earlier.write_text("".join(_json.dumps(r) + "\n" for r in [
        {"type": "session_start", "turn": 0},
        {"type": "user", "turn": 1, "text": "My dog is called Biscuit", "user_id": "alex"},
        {"type": "user", "turn": 2, "text": "I like trains", "user_id": "sam"},
        {"type": "session_end", "turn": 2},
    ]), encoding="utf-8")
    rt.operator.user_turn("Nova, my dog is called Biscuit.", user_id="alex").wait(60.0)
    rt.operator.user_turn("Orion, I like trains.", user_id="sam").wait(60.0)
    assert b"Biscuit" in rt.transcript.read_bytes()
    removed = rt.operator.forget_participant("alex", "alex")
    assert set(removed) == {"Nova", "Orion"}
    for path in (rt.transcript, earlier):
        assert b"Biscuit" not in path.read_bytes() and b"alex" not in path.read_bytes(), path
        assert b"trains" in path.read_bytes()
    # the session goes on writing to the redacted file
    rt.operator.user_turn("Nova, what a day.", user_id="sam").wait(60.0)
    assert any(r.get("text") == "Nova, what a day." for r in rt.records("user"))
    record = rt.records("operator")[-1]
    assert record["control"] == "forget_participant" and record["user"] == "[forgotten]"
    assert record["transcripts_redacted"] == 1 and record["transcript_lines"] > 0 and record["left"] == []


def test_the_operators_pick_replaces_the_outcome_so_no_robot_waits_or_looks_beside_it():
    from m2hri_edge.console.operator import OperatorOverride
    from m2hri_edge.coordination import outcomes
    from m2hri_edge.types import Decision

    class Waiting:
        tau = 0.5

        def decide(self, turn, text, candidates, memory):
            return Decision(turn, ("Nova",), (), "model", 0.5, 0.0, outcome="wait", standby=("Orion",),
                            outcome_reason="Orion r=0.70 >= 0.60 x 0.90: it waits")

        def close(self):
            pass

    override = OperatorOverride(Waiting())
    override.set(("Orion",))
    picked = override.decide(1, "what now?", [], None)
    assert (picked.selected, picked.outcome, picked.standby) == (("Orion",), "answer", ())
    assert outcomes.after_answers(picked, True, {"Orion": False}) is None  # nobody stands in for the pick
    override.set(())
    assert override.decide(2, "what now?", [], None).outcome == "silent"
    assert override.decide(3, "what now?", [], None).outcome == "wait"  # the pick was for one turn
