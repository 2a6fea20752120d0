"""The action library Gamma and the planner schema generated from it."""

from __future__ import annotations

import math

import jsonschema
import pytest
from hypothesis import given
from hypothesis import strategies as st

from m2hri_edge.planning.actions import ActionLibrary
from m2hri_edge.types import Action
from tests.helpers import BOUNDS


def test_schema_lists_library_names_and_bounds(library):
    schema = library.schema(max_actions=3, max_chars=100)
    jsonschema.Draft202012Validator.check_schema(schema)
    variants = {v["properties"]["do"]["const"]: v for v in schema["properties"]["actions"]["items"]["anyOf"]}
    assert set(variants) == {"speak", "gesture", "posture", "head", "walk_to", "turn"}
    assert variants["gesture"]["properties"]["name"]["enum"] == ["nod", "wave", "shrug"]
    assert variants["head"]["properties"]["yaw_rad"] == {
        "type": "number",
        "minimum": -2.0857,
        "maximum": 2.0857,
    }
    assert variants["speak"]["properties"]["text"]["maxLength"] == 100
    assert schema["properties"]["actions"]["maxItems"] == 3


def test_a_new_gesture_changes_the_schema_with_no_other_edit(library):
    bigger = ActionLibrary(gestures=(*library.gestures, "moonwalk"), postures=library.postures, bounds=BOUNDS)
    names = bigger.schema(max_actions=2)["properties"]["actions"]["items"]["anyOf"][1]["properties"]["name"][
        "enum"
    ]
    assert "moonwalk" in names
    assert bigger.parse({"actions": [{"do": "gesture", "name": "moonwalk"}]}, max_actions=2)[1] == []
    assert library.parse({"actions": [{"do": "gesture", "name": "moonwalk"}]}, max_actions=2)[1]


def test_library_from_twin_data_has_the_twin_gestures():
    from twin.library import load_behaviours

    lib = ActionLibrary.from_twin()
    assert set(lib.gestures) == set(load_behaviours().gestures)
    assert len(lib.gestures) >= 12


@pytest.mark.parametrize(
    ("item", "needle"),
    [
        ({"do": "shutdown"}, "unknown action 'shutdown', should be one of: speak, gesture"),
        ({"do": "gesture", "name": "backflip"}, "unknown gesture 'backflip', should be one of: nod"),
        ({"do": "head", "yaw_rad": 3.0, "pitch_rad": 0, "duration_s": 1}, "head.yaw_rad=3 is out of range"),
        ({"do": "head", "yaw_rad": math.nan, "pitch_rad": 0, "duration_s": 1}, "must be finite"),
        ({"do": "walk_to", "x_m": True, "y_m": 0, "theta_rad": 0}, "walk_to.x_m must be a number"),
        ({"do": "walk_to", "x_m": 10, "y_m": 0, "theta_rad": 0}, "walk_to.x_m=10 is out of range"),
        ({"do": "walk_to", "x_m": 0.1, "y_m": 0}, "walk_to needs 'theta_rad'"),
        ({"do": "speak", "text": ""}, "non-empty text"),
        ({"do": "speak", "text": "x" * 500}, "at most 240"),
        ({"do": "speak", "text": "hi", "volume": 11}, "speak takes no parameter 'volume'"),
        ("speak", "each action must be an object"),
    ],
)
def test_bad_actions_are_explained(library, item, needle):
    actions, errors = library.parse({"actions": [item]}, max_actions=4)
    assert actions == ()
    assert any(needle in e for e in errors), errors


def test_one_bad_item_rejects_the_whole_policy(library):
    data = {"actions": [{"do": "speak", "text": "hi"}, {"do": "fly"}]}
    actions, errors = library.parse(data, max_actions=4)
    assert actions == () and len(errors) == 1


def test_limits_on_count_and_motions(library):
    data = {"actions": [{"do": "gesture", "name": "nod"}] * 3}
    assert library.parse(data, max_actions=2)[1]
    assert library.parse(data, max_actions=4, max_motions=2)[1] == [
        "at most 2 gestures or movements are allowed, got 3"
    ]


def test_valid_policy_parses_in_order(library):
    data = {"actions": [{"do": "gesture", "name": "wave"}, {"do": "speak", "text": "Hello"},
                        {"do": "head", "yaw_rad": 0.3, "pitch_rad": -0.1, "duration_s": 1}]}
    actions, errors = library.parse(data, max_actions=4)
    assert errors == []
    assert [a.name for a in actions] == ["gesture", "speak", "head"]
    assert actions[2].params["yaw_rad"] == pytest.approx(0.3)


def test_validate_rechecks_built_actions(library):
    assert library.validate([Action("speak", {"text": "ok"})]) == []
    assert library.validate([Action("turn", {"angle_rad": 9.0})])


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=12,
)


@given(
    st.dictionaries(
        st.sampled_from(
            [
                "do",
                "name",
                "text",
                "yaw_rad",
                "pitch_rad",
                "duration_s",
                "x_m",
                "y_m",
                "theta_rad",
                "angle_rad",
                "extra",
            ]
        ),
        json_values,
        max_size=5,
    )
)
def test_parse_never_returns_an_action_outside_the_library_or_bounds(item):
    lib = ActionLibrary(gestures=("nod",), postures=("Stand",), bounds=BOUNDS)
    actions, errors = lib.parse({"actions": [item]}, max_actions=4)
    for a in actions:
        spec = lib.specs[a.name]
        assert set(a.params) == set(spec.params)
        for k, v in a.params.items():
            p = spec.params[k]
            if p.kind == "number":
                assert isinstance(v, float) and math.isfinite(v) and p.low <= v <= p.high
            elif p.kind == "enum":
                assert v in p.choices
            else:
                assert isinstance(v, str) and 0 < len(v) <= p.max_chars
    assert bool(actions) != bool(errors)
