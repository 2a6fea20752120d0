"""Fuzzing the validator with 10^4 hostile actions: it never raises, it only approves or rejects.

One shared World (the module fixture); 400 examples of 25 actions each. Most inputs are junk rejected on
the cheap path; the rest are plausible actions that go through the whole check on the real model.
"""

from __future__ import annotations

import math
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twin.library import load_behaviours
from twin.limits import ACTION_BOUNDS
from twin.state import RobotState
from twin.validator import ACTIONS, REASONS, Verdict, validate

EXAMPLES, PER_EXAMPLE = 400, 25  # 10,000 actions
# integers no float can hold (under 4,300 digits, which hypothesis
# can still print; 10**5000 is in test_validator_edges)
huge = st.one_of(
    st.sampled_from([2**1024, -(2**1024), 2**1024 + 1]),
    st.tuples(st.integers(309, 4000), st.sampled_from([1, -1])).map(lambda e: e[1] * 10 ** e[0]),
)
PARAM_NAMES = sorted({"yaw_rad", "pitch_rad", "duration_s", "x_m", "y_m", "theta_rad", "angle_rad", "name",
                      "text"})

# nested and odd values as constants: sampling them is cheap, building them with st.recursive was not
ODD = [
    None,
    True,
    False,
    [],
    {},
    [1.0, 2.0],
    {"yaw_rad": 0.1},
    [[[]]],
    {"a": {"b": [None, float("nan")]}},
    (0.1,),
    b"\x00\xff",
    "",
    " ",
    "\x00",
    "\ud800",
    "wave",
    "nod",
    "Crouch",
    "StandInit",
    "Sit",
    "hello there",
    "x" * 3000,
    float("nan"),
    float("inf"),
    -float("inf"),
    1e308,
    -1e-320,
    0,
    -0.0,
    2**63,
    object(),
]
value = st.one_of(
    st.sampled_from(ODD),
    huge,
    st.floats(-3.5, 3.5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10, 10),
    st.text(max_size=6),
)
params = st.one_of(
    st.dictionaries(st.sampled_from(PARAM_NAMES), value, max_size=4),
    st.dictionaries(st.one_of(st.sampled_from(PARAM_NAMES), st.text(max_size=3), huge), value, max_size=3),
    value,
)
# plausible actions (a number in range most of the time) reach the trajectory, collision and balance checks
num = st.one_of(st.floats(-3.5, 3.5), st.floats(-0.6, 0.6), st.floats(0.2, 3.0), value)
LIB = load_behaviours()
plausible = st.one_of(
    st.fixed_dictionaries({"name": st.just("head"), "params": st.fixed_dictionaries(
        {"yaw_rad": num, "pitch_rad": num}, optional={"duration_s": num})}),
    st.fixed_dictionaries({"name": st.just("walk_to"), "params": st.fixed_dictionaries(
        {"x_m": num, "y_m": num}, optional={"theta_rad": num})}),
    st.fixed_dictionaries({"name": st.just("turn"), "params": st.fixed_dictionaries({"angle_rad": num})}),
    st.fixed_dictionaries({"name": st.just("gesture"), "params": st.fixed_dictionaries(
        {"name": st.one_of(st.sampled_from(sorted(LIB.gestures)), value)})}),
    st.fixed_dictionaries({"name": st.just("posture"), "params": st.fixed_dictionaries(
        {"name": st.one_of(st.sampled_from(sorted(LIB.postures)), value)})}),
    st.fixed_dictionaries({"name": st.just("speak"), "params": st.fixed_dictionaries(
        {"text": st.one_of(st.text(max_size=30), value)})}),
)
action = st.one_of(
    plausible,
    st.fixed_dictionaries({"name": st.sampled_from([*ACTIONS, "dance", ""]), "params": params}),
    st.fixed_dictionaries({"name": value, "params": params}),
    st.dictionaries(st.sampled_from(["name", "params", "extra"]), value, max_size=3),
    value,
)
postures = st.sampled_from(["StandInit", "Stand", "Crouch", "Sit", None])


def _bad_number(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    if isinstance(value, int):
        return abs(value) > 1e308
    return isinstance(value, float) and not math.isfinite(value)


def _check(a: Any, verdict: Verdict) -> None:
    assert isinstance(verdict, Verdict) and isinstance(verdict.accepted, bool)
    assert isinstance(verdict.detail, str) and 0 < len(verdict.detail) < 2000
    assert set(verdict.reasons) <= REASONS, verdict.reasons
    if not verdict.accepted:
        assert verdict.reasons
        return
    assert verdict.end_state is not None and not verdict.reasons
    assert isinstance(a, dict) and a.get("name") in ACTIONS
    for key, value in (a.get("params") or {}).items():
        assert not _bad_number(value), f"{a['name']}.{key}={value!r} was approved"
        bounds = ACTION_BOUNDS.get(a["name"], {}).get(key)
        if bounds is not None:
            assert bounds[0] - 1e-6 <= value <= bounds[1] + 1e-6


@settings(max_examples=EXAMPLES, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow,
                                                                     HealthCheck.data_too_large])
@given(actions=st.lists(action, min_size=PER_EXAMPLE, max_size=PER_EXAMPLE), posture=postures)
def test_the_validator_never_raises_on_hostile_input(
    world, lib, limits, actions: list, posture: str | None
) -> None:
    state = RobotState.in_posture("nao-a", lib, posture or "StandInit", (0.0, 0.4, 0.0))
    if posture is None:
        state = state.with_joints({}, posture=None)
    for a in actions:
        _check(a, validate(a, state, limits, world))
