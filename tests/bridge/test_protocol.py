"""The wire protocol: what decodes, what is refused and why, and a fuzz of the decoder."""

from __future__ import annotations

import json
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from m2hri_wire import protocol
from m2hri_wire.protocol import ProtocolError, ReplyCache, decode, encode

ACTION = {"name": "head", "params": {"yaw_rad": 0.3, "pitch_rad": 0.0, "duration_s": 1.0}}
APPROVAL = {"id": "a1", "robot": "nao_a", "action_sha256": "0" * 64, "expires_at": 1e12, "mac": "f" * 64}


def valid_command() -> dict:
    return protocol.command("nao_a", [(ACTION, APPROVAL)], ttl_s=5.0, msg_id="cmd-1")


def test_command_round_trip_keeps_every_field():
    body = valid_command()
    msg = decode(encode(body), allowed=protocol.REQUEST_TYPES)
    assert msg.type == "command" and msg.id == "cmd-1"
    assert msg.body["steps"][0]["action"] == ACTION
    assert msg.body["steps"][0]["approval"] == APPROVAL
    assert msg.body["deadline"] == pytest.approx(msg.body["issued_at"] + 5.0)
    assert msg.body["v"] == protocol.PROTOCOL_VERSION


def test_every_reply_type_round_trips():
    bodies = [
        protocol.message("ack", "c", robot="nao_a", duplicate=False, queued=1),
        protocol.message("progress", "c", step=0, ok=True, detail="x", duration_s=0.1),
        protocol.message("done", "c", ok=True, results=[{"ok": True, "detail": "d", "duration_s": 0.1}]),
        protocol.message("rejected", "c", reason="expired", detail="late"),
        protocol.message("error", "c", reason="bad_message", detail="junk"),
        protocol.message("heartbeat", "h", server_time=1.0),
        protocol.message("stopped", "s", robots=["nao_a"]),
        protocol.message("event", "e", robot="nao_a", event="fall", data={}),
    ]
    for body in bodies:
        assert decode(encode(body, check=True), allowed=protocol.REPLY_TYPES).body == body
    frame = protocol.message("frame", "f", robot="nao_a", width=2, height=1, encoding="rgb8")
    msg = decode(encode(frame, b"\x00" * 6), max_blob_bytes=100, allowed=protocol.REPLY_TYPES)
    assert msg.blob == b"\x00" * 6


@pytest.mark.parametrize(
    ("frames", "words"),
    [
        ([], "empty"),
        ([b"{}", b"", b""], "at most 2"),
        ([b"\xff\xfe"], "UTF-8 JSON"),
        ([b"[1, 2]"], "JSON object"),
        ([b'{"v": 1, "type": "command", "id": "x", "deadline": NaN}'], "UTF-8 JSON"),
        ([b'{"v": 2, "type": "heartbeat", "id": "x"}'], "protocol version 2"),
        ([b'{"v": 1, "type": "launch", "id": "x"}'], "unknown message type"),
        ([b'{"v": 1, "type": "heartbeat", "id": "bad id!"}'], "id"),
        ([b'{"v": 1, "type": "heartbeat", "id": "x", "extra": 1}'], "extra"),
        ([b'{"v": 1, "type": "heartbeat", "id": "x"}', b"blob"], "no binary part"),
        ([b"[" * 60_000], "UTF-8 JSON"),  # nesting deeper than the parser allows
    ],
)
def test_malformed_frames_are_refused_with_a_reason(frames, words):
    with pytest.raises(ProtocolError) as info:
        decode(frames, allowed=protocol.REQUEST_TYPES)
    assert words in str(info.value)


def test_oversized_message_is_refused_before_parsing():
    body = valid_command()
    body["steps"][0]["action"]["params"] = {"text": "x" * 70_000}
    raw = json.dumps(body).encode()
    with pytest.raises(ProtocolError, match="exceeds the limit"):
        decode([raw], max_bytes=protocol.MAX_MESSAGE_BYTES)


def test_command_schema_rejects_bad_steps_and_keeps_the_id_for_the_reply():
    body = valid_command()
    body["steps"] = []
    with pytest.raises(ProtocolError) as info:
        decode([json.dumps(body).encode()], allowed=protocol.REQUEST_TYPES)
    assert info.value.reason == "bad_message" and info.value.msg_id == "cmd-1"
    body["steps"] = [{"action": ACTION}] * (protocol.MAX_STEPS + 1)
    with pytest.raises(ProtocolError, match="steps"):
        decode([json.dumps(body).encode()])


def test_server_side_refuses_reply_types_and_client_side_refuses_requests():
    with pytest.raises(ProtocolError, match="not accepted here"):
        decode(encode(protocol.message("done", "c", ok=True, results=[])), allowed=protocol.REQUEST_TYPES)
    with pytest.raises(ProtocolError, match="not accepted here"):
        decode(encode(valid_command()), allowed=protocol.REPLY_TYPES)


def test_infinite_times_are_refused():
    body = valid_command()
    body["deadline"] = 1e400  # json.dumps writes Infinity; the decoder refuses the constant
    with pytest.raises(ProtocolError):
        decode([json.dumps(body).encode()])


def test_encode_refuses_a_body_that_breaks_the_schema():
    with pytest.raises(ProtocolError):
        encode({"v": 1, "type": "ack", "id": "x"}, check=True)  # ack needs robot


def test_reply_cache_is_bounded_and_evicts_finished_entries_first():
    cache = ReplyCache(capacity=3)
    cache.put("running", {"r": 1}, finished=False)
    for i in range(10):
        cache.put(f"done-{i}", {"d": i}, finished=True)
    assert len(cache) == 3
    assert cache.get("running") == (False, {"r": 1})
    assert cache.get("done-9") == (True, {"d": 9})
    assert cache.get("done-0") is None


# -- fuzz: at least 10^4 untrusted inputs, the decoder only ever raises ProtocolError --------------


def _mutations(rng: random.Random, seed: bytes) -> bytes:
    data = bytearray(seed)
    for _ in range(rng.randint(1, 8)):
        op = rng.random()
        pos = rng.randrange(len(data) + 1)
        if op < 0.4 and data:
            data[min(pos, len(data) - 1)] = rng.randrange(256)
        elif op < 0.7:
            data[pos:pos] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif data:
            del data[pos : pos + rng.randint(1, 16)]
    return bytes(data)


def _json_value(rng: random.Random, depth: int = 0):
    kinds = ["int", "float", "str", "bool", "null"] + (["list", "dict"] if depth < 4 else [])
    kind = rng.choice(kinds)
    if kind == "int":
        return rng.choice([0, -1, 1, 2**63, -(2**70), rng.randint(-1000, 1000)])
    if kind == "float":
        return rng.choice([0.5, -1e308, 1e-300, rng.uniform(-1e6, 1e6)])
    if kind == "str":
        return rng.choice(["", "command", "nao_a", "x" * rng.randint(0, 100), "\u0000", "é"])
    if kind == "bool":
        return rng.random() < 0.5
    if kind == "null":
        return None
    if kind == "list":
        return [_json_value(rng, depth + 1) for _ in range(rng.randint(0, 4))]
    return {
        rng.choice(list(valid_command()) + ["x"]): _json_value(rng, depth + 1)
        for _ in range(rng.randint(0, 6))
    }


def test_decoder_fuzz_twenty_thousand_inputs_never_crash():
    rng = random.Random(20261214)
    seeds = [
        encode(valid_command())[0],
        encode(protocol.message("heartbeat", "h"))[0],
        encode(protocol.message("stop", "s", robot="*"))[0],
    ]
    accepted = refused = 0
    for i in range(20_000):
        r = i % 4
        if r == 0:
            frames = [_mutations(rng, rng.choice(seeds))]
        elif r == 1:
            frames = [bytes(rng.randrange(256) for _ in range(rng.randint(0, 200)))]
        elif r == 2:
            body = valid_command()
            key = rng.choice(list(body))
            body[key] = _json_value(rng)
            frames = [json.dumps(body).encode()]
        else:
            frames = [json.dumps(_json_value(rng)).encode()] * rng.randint(1, 3)
        try:
            msg = decode(frames, allowed=protocol.REQUEST_TYPES)
        except ProtocolError as exc:
            assert exc.reason in protocol.REASONS
            refused += 1
        else:
            # whatever got through is a well-formed request
            assert msg.type in protocol.REQUEST_TYPES and msg.body["v"] == protocol.PROTOCOL_VERSION
            accepted += 1
    assert accepted + refused == 20_000
    assert refused > 15_000


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=20),
        lambda children: (
            st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=10), children, max_size=5)
        ),
        max_leaves=20,
    )
)
def test_decoder_property_any_json_is_decoded_or_refused(value):
    raw = json.dumps(value, allow_nan=True).encode()
    try:
        decode([raw], allowed=protocol.REQUEST_TYPES)
    except ProtocolError as exc:
        assert exc.reason in protocol.REASONS
