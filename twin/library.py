"""Behaviour as data: the gesture and posture library read from ``twin/data/*.toml``.

A gesture is a keyframe trajectory: each keyframe gives a time (seconds from the gesture's start) and joint
angles; joints a keyframe does not name keep their previous value, joints listed in ``relative`` are offsets
from where the gesture started (so a nod works whichever way the head points), and ``rest = true`` returns
every joint the gesture moved to its starting angle. Postures are named joint sets joined by transitions
(NAOqi's goToPosture walks this graph). The planner reads the names from here, so a gesture added to the TOML
appears in its schema without code changes.

Example:
    >>> lib = load_behaviours()
    >>> sorted(lib.gestures)[:3]
    ['beckon', 'bow', 'celebrate']
"""

from __future__ import annotations

import functools
import math
import tomllib
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

DATA_DIR = Path(__file__).with_name("data")

# NAO V6 body joints in the model's order (checked against the URDF when a World loads it)
NAO_JOINTS = (
    "HeadYaw", "HeadPitch",
    "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
    "RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll",
    "LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw", "LHand",
    "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw", "RHand",
)  # fmt: skip
_JOINT_SET = frozenset(NAO_JOINTS)

Support = Literal["feet", "seated"]
Requires = Literal["standing", "any"]
_MAX_KEYFRAMES = 64
_MAX_DURATION_S = 30.0


class LibraryError(ValueError):
    """A behaviour file is malformed; the message names the file, the entry and what was wrong."""


@dataclass(frozen=True)
class Keyframe:
    """Joint targets reached at ``t_s`` seconds after the gesture starts (``rest``: back to the start)."""

    t_s: float
    joints: Mapping[str, float] = field(default_factory=dict)
    rest: bool = False


@dataclass(frozen=True)
class Gesture:
    """A named keyframe trajectory.

    Attributes:
        name: the name the planner uses.
        description: one line for the planner's prompt.
        keyframes: in time order; times strictly increase.
        relative: joints whose keyframe values are offsets from the starting angle.
        requires: "standing" (legs must be in a standing posture) or "any".
    """

    name: str
    description: str
    keyframes: tuple[Keyframe, ...]
    relative: frozenset[str] = frozenset()
    requires: Requires = "standing"

    @property
    def duration_s(self) -> float:
        return self.keyframes[-1].t_s

    @property
    def joints(self) -> frozenset[str]:
        """Every joint the gesture moves."""
        return frozenset(j for k in self.keyframes for j in k.joints)


@dataclass(frozen=True)
class Posture:
    """A named whole-body joint set, and what the robot stands or sits on there.

    Attributes:
        support: what carries the weight ("feet": both soles flat; balance is checked over them).
        standing: upright on extended legs, so the robot may walk, turn and make standing gestures. A
            squat also rests on flat feet but is not standing: NAOqi's moveTo would first stand the robot
            up, a whole-body move the twin would not have checked, so the planner must ask for it.
    """

    name: str
    joints: Mapping[str, float]
    support: Support = "feet"
    description: str = ""
    standing: bool = False


@dataclass(frozen=True)
class Transition:
    """A direct, validated move between two postures (either direction)."""

    a: str
    b: str
    duration_s: float
    support: Support = "feet"
    # optional intermediate joint sets, in order from a to b
    via: tuple[Mapping[str, float], ...] = ()


@dataclass(frozen=True)
class Behaviours:
    """The whole library: gestures, postures and the posture transition graph."""

    gestures: Mapping[str, Gesture]
    postures: Mapping[str, Posture]
    transitions: tuple[Transition, ...] = ()
    source: str = ""

    def route(self, start: str, goal: str) -> list[tuple[Transition, bool]]:
        """The shortest chain of transitions from ``start`` to ``goal``.

        Returns:
            (transition, forward) pairs; ``forward`` is False when the transition is walked from b to a.

        Raises:
            KeyError: an unknown posture or no route.
        """
        for name in (start, goal):
            if name not in self.postures:
                raise KeyError(f"unknown posture {name!r}; postures are {', '.join(sorted(self.postures))}")
        prev: dict[str, tuple[str, Transition, bool] | None] = {start: None}
        queue = deque([start])
        while queue:
            node = queue.popleft()
            if node == goal:
                break
            for tr in self.transitions:
                for here, there, forward in ((tr.a, tr.b, True), (tr.b, tr.a, False)):
                    if here == node and there not in prev:
                        prev[there] = (node, tr, forward)
                        queue.append(there)
        if goal not in prev:
            raise KeyError(f"no transition route from {start!r} to {goal!r}")
        path: list[tuple[Transition, bool]] = []
        node = goal
        while (step := prev[node]) is not None:
            node, tr, forward = step
            path.append((tr, forward))
        return path[::-1]


def _err(where: str, message: str) -> LibraryError:
    return LibraryError(f"{where}: {message}")


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(where, f"expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise _err(where, f"expected a finite number, got {value!r}")
    return float(value)


def _joint_table(value: Any, where: str) -> dict[str, float]:
    if not isinstance(value, dict):
        raise _err(where, f"expected a table of joint angles, got {type(value).__name__}")
    unknown = sorted(set(value) - _JOINT_SET)
    if unknown:
        raise _err(where, f"unknown joint {unknown[0]!r}; NAO joints are {', '.join(NAO_JOINTS)}")
    return {k: _number(v, f"{where}.{k}") for k, v in value.items()}


def _check_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise _err(where, f"unknown key {unknown[0]!r}; allowed keys are {', '.join(sorted(allowed))}")


def parse_gesture(name: str, table: Any, where: str) -> Gesture:
    """Builds one :class:`Gesture` from its TOML table, checking every field."""
    if not isinstance(table, dict):
        raise _err(where, "expected a table")
    _check_keys(table, {"description", "keyframes", "relative", "requires"}, where)
    relative = table.get("relative", [])
    if not isinstance(relative, list) or any(r not in _JOINT_SET for r in relative):
        raise _err(f"{where}.relative", f"expected a list of NAO joint names, got {relative!r}")
    requires = table.get("requires", "standing")
    if requires not in ("standing", "any"):
        raise _err(f"{where}.requires", f"{requires!r} is not allowed; use 'standing' or 'any'")
    frames_raw = table.get("keyframes")
    if not isinstance(frames_raw, list) or not frames_raw:
        raise _err(f"{where}.keyframes", "expected a non-empty array of keyframes")
    if len(frames_raw) > _MAX_KEYFRAMES:
        raise _err(f"{where}.keyframes", f"at most {_MAX_KEYFRAMES} keyframes")
    frames: list[Keyframe] = []
    last_t = 0.0
    for i, raw in enumerate(frames_raw):
        at = f"{where}.keyframes[{i}]"
        if not isinstance(raw, dict):
            raise _err(at, "expected a table")
        _check_keys(raw, {"t", "joints", "rest"}, at)
        t = _number(raw.get("t"), f"{at}.t")
        if t <= last_t or t > _MAX_DURATION_S:
            raise _err(f"{at}.t", f"times must increase from 0 and stay within {_MAX_DURATION_S} s, got {t}")
        last_t = t
        rest = raw.get("rest", False)
        if not isinstance(rest, bool):
            raise _err(f"{at}.rest", "expected true or false")
        joints = _joint_table(raw.get("joints", {}), f"{at}.joints")
        if not joints and not rest:
            raise _err(at, "a keyframe needs joints or rest = true")
        frames.append(Keyframe(t_s=t, joints=MappingProxyType(joints), rest=rest))
    description = table.get("description", "")
    if not isinstance(description, str):
        raise _err(f"{where}.description", "expected a string")
    return Gesture(name, description, tuple(frames), frozenset(relative), requires)


def _parse_postures(data: dict[str, Any], where: str) -> tuple[dict[str, Posture], tuple[Transition, ...]]:
    _check_keys(data, {"postures", "transitions"}, where)
    postures: dict[str, Posture] = {}
    for name, table in data.get("postures", {}).items():
        at = f"{where}: postures.{name}"
        if not isinstance(table, dict):
            raise _err(at, "expected a table")
        _check_keys(table, {"joints", "support", "standing", "description"}, at)
        joints = _joint_table(table.get("joints"), f"{at}.joints")
        missing = [j for j in NAO_JOINTS if j not in joints]
        if missing:
            raise _err(f"{at}.joints", f"a posture sets every joint; missing {', '.join(missing)}")
        support = table.get("support", "feet")
        if support not in ("feet", "seated"):
            raise _err(f"{at}.support", f"{support!r} is not allowed; use 'feet' or 'seated'")
        standing = table.get("standing", False)
        if not isinstance(standing, bool):
            raise _err(f"{at}.standing", f"expected true or false, got {standing!r}")
        if standing and support != "feet":
            raise _err(f"{at}.standing",
                       f"a {support} posture cannot be standing; standing needs support 'feet'")
        postures[name] = Posture(
            name, MappingProxyType(joints), support, str(table.get("description", "")), standing
        )
    transitions: list[Transition] = []
    for i, raw in enumerate(data.get("transitions", [])):
        at = f"{where}: transitions[{i}]"
        if not isinstance(raw, dict):
            raise _err(at, "expected a table")
        _check_keys(raw, {"between", "duration_s", "support", "via"}, at)
        between = raw.get("between")
        if not (isinstance(between, list) and len(between) == 2 and all(b in postures for b in between)):
            raise _err(f"{at}.between", f"expected two posture names from {', '.join(sorted(postures))}")
        duration = _number(raw.get("duration_s"), f"{at}.duration_s")
        if not 0.1 <= duration <= _MAX_DURATION_S:
            raise _err(f"{at}.duration_s", f"must be within 0.1..{_MAX_DURATION_S} s")
        support = raw.get("support", "feet")
        if support not in ("feet", "seated"):
            raise _err(f"{at}.support", f"{support!r} is not allowed; use 'feet' or 'seated'")
        via = tuple(
            MappingProxyType(_joint_table(v, f"{at}.via[{k}]")) for k, v in enumerate(raw.get("via", []))
        )
        transitions.append(Transition(between[0], between[1], duration, support, via))
    return postures, tuple(transitions)


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise LibraryError(f"{path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise LibraryError(f"{path}: not valid TOML: {exc}") from None


def load_behaviours_from(gestures_path: Path, postures_path: Path) -> Behaviours:
    """Reads and checks a gesture file and a posture file (tests and labs may use their own)."""
    gestures_data = _read_toml(gestures_path)
    gestures = {name: parse_gesture(name, t, f"{gestures_path}: {name}") for name, t in gestures_data.items()}
    postures, transitions = _parse_postures(_read_toml(postures_path), str(postures_path))
    if not postures:
        raise LibraryError(f"{postures_path}: no postures defined")
    return Behaviours(
        gestures=MappingProxyType(gestures),
        postures=MappingProxyType(postures),
        transitions=transitions,
        source=f"{gestures_path}, {postures_path}",
    )


@functools.lru_cache(maxsize=1)
def load_behaviours() -> Behaviours:
    """The library shipped in ``twin/data`` (cached; the result is immutable)."""
    return load_behaviours_from(DATA_DIR / "gestures.toml", DATA_DIR / "postures.toml")


def check_posture(name: str, key: str = "twin.initial_posture") -> str | None:
    """None when ``name`` is a posture of the shipped library, else what is wrong (naming ``key``)."""
    postures = load_behaviours().postures
    if name not in postures:
        return f"{key}: {name!r} is not a posture; use one of {', '.join(sorted(postures))}"
    return None
