"""The behaviour files: parsing, clear errors, posture routes; and twin imports without the LLM stack."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from twin.library import NAO_JOINTS, LibraryError, load_behaviours, load_behaviours_from
from twin.limits import ACTION_BOUNDS
from twin.model import load_description

REPO = Path(__file__).resolve().parents[2]
POSTURES = REPO / "twin" / "data" / "postures.toml"


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "gestures.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_every_gesture_names_real_joints_and_has_increasing_times() -> None:
    lib = load_behaviours()
    for g in lib.gestures.values():
        assert g.description
        times = [k.t_s for k in g.keyframes]
        assert times == sorted(times) and len(set(times)) == len(times)
        assert g.joints <= set(NAO_JOINTS)


def test_a_new_gesture_in_toml_appears_without_code(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        '[salute]\ndescription = "salutes"\n[[salute.keyframes]]\nt '
        '= 1.0\njoints = { RShoulderPitch = -0.5 }\n',
    )
    lib = load_behaviours_from(path, POSTURES)
    assert list(lib.gestures) == ["salute"]
    assert lib.gestures["salute"].duration_s == 1.0


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("[g]\n[[g.keyframes]]\nt = 1.0\njoints = { Tail = 0.1 }\n", "unknown joint 'Tail'"),
        ("[g]\n[[g.keyframes]]\nt = 1.0\njoints = { HeadYaw = true }\n", "expected a number"),
        ("[g]\n[[g.keyframes]]\nt = 1.0\njoints = { HeadYaw = nan }\n", "finite"),
        (
            "[g]\n[[g.keyframes]]\nt = 2.0\njoints = { HeadYaw "
            "= 0.1 }\n[[g.keyframes]]\nt = 1.0\nrest = true\n",
            "increase",
        ),
        ("[g]\nkeyframes = []\n", "non-empty"),
        ("[g]\nspeed = 2\n[[g.keyframes]]\nt = 1.0\nrest = true\n", "unknown key 'speed'"),
        ('[g]\nrequires = "flying"\n[[g.keyframes]]\nt = 1.0\nrest = true\n', "requires"),
        ("[g\n", "not valid TOML"),
    ],
)
def test_malformed_gesture_files_say_what_and_where(tmp_path: Path, text: str, fragment: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(LibraryError) as err:
        load_behaviours_from(path, POSTURES)
    assert fragment in str(err.value)
    assert str(path) in str(err.value)


def test_posture_routes_follow_the_transition_graph() -> None:
    lib = load_behaviours()
    route = [(tr.a, tr.b, fwd) for tr, fwd in lib.route("Stand", "Sit")]
    assert route == [("StandInit", "Stand", False), ("StandInit", "Crouch", True), ("Crouch", "Sit", True)]
    assert lib.route("Sit", "Sit") == []
    with pytest.raises(KeyError, match="Handstand"):
        lib.route("Stand", "Handstand")


def test_the_model_keeps_naos_tree_mass_and_limits_without_meshes() -> None:
    desc = load_description()
    assert desc.joint_names == NAO_JOINTS
    assert desc.mass_kg == pytest.approx(5.3, abs=0.1)  # NAO V6 weighs about 5.3 kg
    assert "<mesh" not in desc.urdf and ".stl" not in desc.urdf and ".obj" not in desc.urdf
    head_yaw = next(j for j in desc.joints if j.name == "HeadYaw")
    assert (head_yaw.lower_rad, head_yaw.upper_rad) == pytest.approx(
        ACTION_BOUNDS["head"]["yaw_rad"], abs=1e-3
    )
    assert head_yaw.velocity_rad_s > 5


def test_twin_imports_without_the_llm_stack_or_m2hri_edge() -> None:
    code = (
        "import sys\n"
        "import twin.library, twin.limits, twin.validator, twin.approval, twin.world, twin.mirror\n"
        "import twin.render, twin.replay\n"
        "bad = [m for m in ('m2hri_edge', 'llama_cpp', 'torch', 'sentence_transformers')\n"
        "       if m in sys.modules]\n"
        "assert not bad, bad\n"
        "assert 'pybullet' not in sys.modules, 'pybullet is imported lazily'\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
