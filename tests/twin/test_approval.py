"""Approvals bind the exact action to one robot for a limited time."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twin.approval import ApprovalError, action_sha256, approve, canonical_json, verify

KEY = b"0123456789abcdef0123456789abcdef"
WAVE = {"name": "gesture", "params": {"name": "wave"}}


def test_an_approval_verifies_for_its_robot_and_action() -> None:
    a = approve("nao-a", WAVE, key=KEY, ttl_s=5.0, now=100.0)
    assert set(a) == {"id", "robot", "action_sha256", "expires_at", "mac"}
    verify(a, "nao-a", WAVE, key=KEY, now=104.9)
    # it survives the wire
    verify(json.loads(json.dumps(a)), "nao-a", json.loads(json.dumps(WAVE)), key=KEY, now=101.0)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (lambda a: (a, "nao-b", WAVE, 101.0), "wrong_robot"),
        (lambda a: (a, "nao-a", {"name": "gesture", "params": {"name": "bow"}}, 101.0), "action_changed"),
        (lambda a: (a, "nao-a", WAVE, 105.5), "expired"),
        (lambda a: (None, "nao-a", WAVE, 101.0), "missing"),
        (lambda a: ({k: v for k, v in a.items() if k != "mac"}, "nao-a", WAVE, 101.0), "malformed"),
        (lambda a: ({**a, "robot": "nao-b"}, "nao-b", WAVE, 101.0), "bad_mac"),
        (lambda a: ({**a, "expires_at": 1e12}, "nao-a", WAVE, 101.0), "bad_mac"),
        (lambda a: ({**a, "mac": "0" * 64}, "nao-a", WAVE, 101.0), "bad_mac"),
    ],
)
def test_tampering_is_refused_with_the_reason(change, reason: str) -> None:
    a = approve("nao-a", WAVE, key=KEY, ttl_s=5.0, now=100.0)
    approval, robot, action, now = change(a)
    with pytest.raises(ApprovalError) as err:
        verify(approval, robot, action, key=KEY, now=now)
    assert err.value.reason == reason


def test_another_key_does_not_verify() -> None:
    a = approve("nao-a", WAVE, key=KEY, ttl_s=5.0, now=100.0)
    with pytest.raises(ApprovalError) as err:
        verify(a, "nao-a", WAVE, key=b"another key of 32 bytes........", now=101.0)
    assert err.value.reason == "bad_mac"


def test_short_keys_and_bad_ttl_are_refused() -> None:
    with pytest.raises(ApprovalError):
        approve("nao-a", WAVE, key=b"short", ttl_s=5.0)
    with pytest.raises(ValueError):
        approve("nao-a", WAVE, key=KEY, ttl_s=0.0)
    with pytest.raises(ValueError):
        approve("nao-a", WAVE, key=KEY, ttl_s=float("nan"))


def test_hash_ignores_key_order_and_sees_every_value_change() -> None:
    a = {"name": "walk_to", "params": {"x_m": 0.5, "y_m": 0.0}}
    b = {"params": {"y_m": 0.0, "x_m": 0.5}, "name": "walk_to"}
    assert action_sha256(a) == action_sha256(b)
    assert action_sha256(a) != action_sha256({"name": "walk_to", "params": {"x_m": 0.5000001, "y_m": 0.0}})
    assert canonical_json({"b": 1, "a": "é"}) == '{"a":"é","b":1}'


def test_non_finite_actions_cannot_be_approved() -> None:
    with pytest.raises(ApprovalError) as err:
        approve("nao-a", {"name": "turn", "params": {"angle_rad": float("nan")}}, key=KEY, ttl_s=5.0)
    assert err.value.reason == "malformed"


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=8,
)


@settings(max_examples=60, deadline=None)
@given(params=st.dictionaries(st.text(max_size=8), json_values, max_size=4), other=json_values)
def test_any_change_to_the_params_breaks_the_approval(params: dict, other: object) -> None:
    action = {"name": "gesture", "params": params}
    a = approve("nao-a", action, key=KEY, ttl_s=5.0, now=0.0)
    verify(a, "nao-a", action, key=KEY, now=1.0)
    changed = {"name": "gesture", "params": {**params, "__extra__": other}}
    with pytest.raises(ApprovalError):
        verify(a, "nao-a", changed, key=KEY, now=1.0)
