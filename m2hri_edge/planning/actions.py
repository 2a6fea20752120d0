"""The action library Gamma: parameterized primitives, their bounds, and the planner's JSON schema.

Gesture and posture names and the numeric bounds come from the twin's behaviour data
(``twin.library`` and ``twin.limits``), so a gesture added there appears in the schema with no
edit here. The schema is generated per agent because personality caps speech length and the number
of motions.

The model writes compact objects, ``{"do": "gesture", "name": "wave"}``; :meth:`ActionLibrary.parse`
turns them into :class:`~m2hri_edge.types.Action` values or explains, in words a model can act on,
what was wrong.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from m2hri_edge.types import Action

MOTION_ACTIONS = ("gesture", "posture", "head", "walk_to", "turn")


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: a bounded number, a name from a set, or bounded text."""

    kind: str  # "number" | "enum" | "text"
    low: float = 0.0
    high: float = 0.0
    choices: tuple[str, ...] = ()
    max_chars: int = 0


@dataclass(frozen=True)
class ActionSpec:
    """An action primitive and its parameters, in call order."""

    name: str
    params: Mapping[str, ParamSpec]
    summary: str


@dataclass(frozen=True)
class ActionLibrary:
    """Gamma: every action an agent may emit, with typed, bounded parameters."""

    gestures: tuple[str, ...]
    postures: tuple[str, ...]
    bounds: Mapping[str, Mapping[str, tuple[float, float]]]
    max_speech_chars: int = 240
    specs: dict[str, ActionSpec] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.gestures or not self.postures:
            raise ValueError("the action library needs at least one gesture and one posture")

        def num(action: str, param: str) -> ParamSpec:
            try:
                low, high = self.bounds[action][param]
            except KeyError:
                raise ValueError(f"no bounds for {action}.{param} in the twin's limits") from None
            return ParamSpec("number", low=float(low), high=float(high))

        specs = {
            "speak": ActionSpec("speak", {"text": ParamSpec("text", max_chars=self.max_speech_chars)},
                                "say text aloud"),
            "gesture": ActionSpec("gesture", {"name": ParamSpec("enum", choices=self.gestures)},
                                  "play a gesture"),
            "posture": ActionSpec("posture", {"name": ParamSpec("enum", choices=self.postures)},
                                  "go to a posture"),
            "head": ActionSpec(
                "head",
                {p: num("head", p) for p in ("yaw_rad", "pitch_rad", "duration_s")},
                "turn the head (yaw left+, pitch down+)",
            ),
            "walk_to": ActionSpec(
                "walk_to",
                {p: num("walk_to", p) for p in ("x_m", "y_m", "theta_rad")},
                "walk relative to yourself (x forward, y left)",
            ),
            "turn": ActionSpec("turn", {"angle_rad": num("turn", "angle_rad")}, "turn on the spot (left+)"),
        }
        object.__setattr__(self, "specs", specs)

    @classmethod
    def from_twin(cls, max_speech_chars: int = 240) -> ActionLibrary:
        """The library as the twin's behaviour data defines it."""
        from twin.library import load_behaviours
        from twin.limits import ACTION_BOUNDS

        behaviours = load_behaviours()
        return cls(
            gestures=tuple(sorted(behaviours.gestures)),
            postures=tuple(sorted(behaviours.postures)),
            bounds=ACTION_BOUNDS,
            max_speech_chars=max_speech_chars,
        )

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.specs)

    # -- schema -----------------------------------------------------------------------------------

    def schema(self, *, max_actions: int, max_chars: int | None = None,
               min_actions: int = 0) -> dict[str, Any]:
        """The JSON schema of a policy: ``{"actions": [ {"do": ..., params...}, ... ]}``.

        A policy may be empty (stay silent); ``min_actions`` narrows that for a model that was asked
        to answer. Limits by kind (motions per reply) are enforced after parsing: JSON schema cannot
        count items by kind.
        """
        limit = min(max_chars or self.max_speech_chars, self.max_speech_chars)
        variants = []
        for spec in self.specs.values():
            props: dict[str, Any] = {"do": {"const": spec.name}}
            for pname, p in spec.params.items():
                if p.kind == "number":
                    props[pname] = {"type": "number", "minimum": p.low, "maximum": p.high}
                elif p.kind == "enum":
                    props[pname] = {"type": "string", "enum": list(p.choices)}
                else:
                    props[pname] = {"type": "string", "minLength": 1, "maxLength": limit}
            variants.append(
                {
                    "type": "object",
                    "properties": props,
                    "required": ["do", *spec.params],
                    "additionalProperties": False,
                }
            )
        return {
            "type": "object",
            "properties": {"actions": {"type": "array", "items": {"anyOf": variants}, "maxItems": max_actions,
                                       **({"minItems": min_actions} if min_actions else {})}},
            "required": ["actions"],
            "additionalProperties": False,
        }

    def describe(self) -> str:
        """A compact description of the library for the system prompt."""
        lines = []
        for spec in self.specs.values():
            args = []
            for pname, p in spec.params.items():
                if p.kind == "number":
                    args.append(f"{pname}: {p.low:g}..{p.high:g}")
                elif p.kind == "enum":
                    args.append(f"{pname}: one of {', '.join(p.choices)}")
                else:
                    args.append(f"{pname}: text")
            lines.append(f"- {spec.name}({'; '.join(args)}): {spec.summary}")
        return "\n".join(lines)

    # -- parsing ----------------------------------------------------------------------------------

    def parse(
        self, data: Any, *, max_actions: int, max_chars: int | None = None, max_motions: int | None = None
    ) -> tuple[tuple[Action, ...], list[str]]:
        """Validates a decoded policy. Returns (actions, errors); actions is empty when errors exist.

        Nothing partial comes back: one bad item rejects the whole policy.
        """
        if not isinstance(data, Mapping) or set(data) != {"actions"}:
            return (), ['the reply must be an object with exactly one key, "actions"']
        items = data["actions"]
        if not isinstance(items, list):
            return (), ['"actions" must be a list']
        errors: list[str] = []
        if len(items) > max_actions:
            errors.append(f"at most {max_actions} actions are allowed, got {len(items)}")
        actions: list[Action] = []
        for i, item in enumerate(items):
            action, err = self.parse_one(item, max_chars=max_chars)
            if err:
                errors.append(f"action {i + 1}: {err}")
            elif action is not None:
                actions.append(action)
        if max_motions is not None:
            motions = sum(a.name in MOTION_ACTIONS for a in actions)
            if motions > max_motions:
                errors.append(f"at most {max_motions} gestures or movements are allowed, got {motions}")
        return (() if errors else tuple(actions)), errors

    def parse_one(self, item: Any, *, max_chars: int | None = None) -> tuple[Action | None, str]:
        """Validates one ``{"do": ..., ...}`` object."""
        if not isinstance(item, Mapping):
            return None, "each action must be an object"
        name = item.get("do")
        if not isinstance(name, str) or name not in self.specs:
            return None, f"unknown action {name!r}, should be one of: {', '.join(self.specs)}"
        spec = self.specs[name]
        extra = sorted(set(item) - {"do"} - set(spec.params))
        if extra:
            return None, (f"{name} takes no parameter {extra[0]!r}; "
                          f"parameters are {', '.join(spec.params) or 'none'}")
        params: dict[str, Any] = {}
        for pname, p in spec.params.items():
            if pname not in item:
                return None, f"{name} needs {pname!r}"
            value = item[pname]
            err = _check_param(name, pname, p, value, max_chars)
            if err:
                return None, err
            params[pname] = float(value) if p.kind == "number" else value
        return Action(name, params), ""

    def validate(self, actions: Sequence[Action]) -> list[str]:
        """Re-checks already-built actions (for example from an operator) against the library."""
        errors = []
        for a in actions:
            _, err = self.parse_one({"do": a.name, **dict(a.params)})
            if err:
                errors.append(err)
        return errors


def _check_param(action: str, pname: str, p: ParamSpec, value: Any, max_chars: int | None) -> str:
    if p.kind == "number":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{action}.{pname} must be a number, got {value!r}"
        if not math.isfinite(value):
            return f"{action}.{pname} must be finite, got {value!r}"
        if not p.low <= value <= p.high:
            return f"{action}.{pname}={value:g} is out of range {p.low:g}..{p.high:g}"
        return ""
    if p.kind == "enum":
        if value not in p.choices:
            return f"unknown {action} {value!r}, should be one of: {', '.join(p.choices)}"
        return ""
    if not isinstance(value, str) or not value.strip():
        return f"{action}.{pname} must be non-empty text"
    limit = min(max_chars or p.max_chars, p.max_chars)
    if len(value) > limit:
        return f"{action}.{pname} is {len(value)} characters; at most {limit} are allowed"
    return ""
