"""The NAO V6 kinematic model: qibullet's ``nao.urdf`` with primitive shapes instead of meshes.

qibullet (Apache-2.0, SoftBank Robotics) ships ``nao.urdf`` with NAO's real kinematic tree, joint limits and
masses. Its meshes are under a restrictive EULA, so this module never touches them: it reads the URDF from the
installed package at run time, keeps the 26 body joints (head, arms with the hand opening, legs), folds the
finger and sensor frames away, and gives each link boxes, capsules or a sphere sized from NAO V6's documented
link lengths (upper arm 105 mm, forearm 55.95 mm, hand 57.75 mm, thigh 100 mm, tibia 102.9 mm, foot height
45.11 mm, neck 126.5 mm). Nothing derived from their file is written into this repository; the derived URDF
exists only in memory and in a temporary file while PyBullet loads it.

Parsing needs only the standard library, so :mod:`twin.limits` can read limits without PyBullet.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# Geometry of the primitive shapes, per link, in the link's own frame (metres). Kinds: "box" (half extents),
# "capsule" along x or z (radius, half length of the straight part), "sphere" (radius).
# Collision shapes are a few millimetres slimmer than the visuals so resting contacts (arm beside torso)
# are not reported as collisions.
_SHAPES: dict[str, list[tuple[str, tuple[float, float, float], tuple[float, ...]]]] = {
    # the torso box ends below the neck (z 0.1265) and above the hips (z -0.085)
    "torso": [
        ("box", (-0.008, 0.0, 0.022), (0.048, 0.058, 0.080)),
        ("box", (-0.010, 0.0, -0.068), (0.042, 0.072, 0.018)),
    ],
    "Head": [("sphere", (-0.002, 0.0, 0.058), (0.062,))],
    "LBicep": [("capsule_x", (0.052, 0.0, 0.0), (0.026, 0.030))],
    "RBicep": [("capsule_x", (0.052, 0.0, 0.0), (0.026, 0.030))],
    "LForeArm": [("capsule_x", (0.030, 0.0, 0.0), (0.022, 0.018))],
    "RForeArm": [("capsule_x", (0.030, 0.0, 0.0), (0.022, 0.018))],
    "l_wrist": [("box", (0.045, 0.0, -0.004), (0.035, 0.016, 0.022))],
    "r_wrist": [("box", (0.045, 0.0, -0.004), (0.035, 0.016, 0.022))],
    "LThigh": [("capsule_z", (0.0, 0.0, -0.050), (0.032, 0.026))],
    "RThigh": [("capsule_z", (0.0, 0.0, -0.050), (0.032, 0.026))],
    "LTibia": [("capsule_z", (0.0, 0.0, -0.052), (0.030, 0.028))],
    "RTibia": [("capsule_z", (0.0, 0.0, -0.052), (0.030, 0.028))],
    "l_ankle": [("box", (0.022, 0.002, -0.033), (0.080, 0.044, 0.012))],
    "r_ankle": [("box", (0.022, -0.002, -0.033), (0.080, 0.044, 0.012))],
}
# visuals only: shoulder and knee caps make the silhouette read as a NAO in renders
_VISUAL_ONLY: dict[str, list[tuple[str, tuple[float, float, float], tuple[float, ...]]]] = {
    "LShoulder": [("sphere", (0.0, 0.0, 0.0), (0.032,))],
    "RShoulder": [("sphere", (0.0, 0.0, 0.0), (0.032,))],
    "LElbow": [("sphere", (0.0, 0.0, 0.0), (0.024,))],
    "RElbow": [("sphere", (0.0, 0.0, 0.0), (0.024,))],
    "Neck": [("capsule_z", (0.0, 0.0, -0.02), (0.02, 0.01))],
}
_VISUAL_GROW_M = 0.004

# links that keep their place in the tree; all other links (fingers, sensor frames) are dropped
_KEPT_LINKS = (
    "torso", "Neck", "Head",
    "LShoulder", "LBicep", "LElbow", "LForeArm", "l_wrist", "l_gripper",
    "RShoulder", "RBicep", "RElbow", "RForeArm", "r_wrist", "r_gripper",
    "LPelvis", "LHip", "LThigh", "LTibia", "LAnklePitch", "l_ankle",
    "RPelvis", "RHip", "RThigh", "RTibia", "RAnklePitch", "r_ankle",
)  # fmt: skip

SOLE_LENGTH_M = 0.160
SOLE_WIDTH_M = 0.088
# sole centre relative to the sole frame (the ankle's projection): NAO's foot reaches further forward
SOLE_CENTRE_X_M = 0.022


def sole_corners() -> np.ndarray:
    """(4, 3) corners of a sole in its sole frame (the ankle's projection on the floor)."""
    hx, hy = SOLE_LENGTH_M / 2, SOLE_WIDTH_M / 2
    cx = SOLE_CENTRE_X_M
    return np.array([[cx - hx, -hy, 0.0], [cx + hx, -hy, 0.0], [cx + hx, hy, 0.0], [cx - hx, hy, 0.0]])


class ModelError(RuntimeError):
    """The NAO model cannot be built (for example qibullet is not installed)."""


@dataclass(frozen=True)
class JointInfo:
    """One movable joint of the NAO tree, with the limits from the URDF."""

    name: str
    parent: str
    child: str
    lower_rad: float
    upper_rad: float
    velocity_rad_s: float
    effort_nm: float


@dataclass(frozen=True)
class NaoDescription:
    """What the twin needs from the model: the derived URDF text and named frames.

    Attributes:
        urdf: the derived URDF (primitive shapes only).
        joints: the movable joints in URDF order.
        mass_kg: total mass of the kept links.
        camera_top: (xyz, rpy) of the top camera in the ``Head`` frame.
        sole: (xyz) of each sole frame in its ankle frame (``l_ankle``/``r_ankle``).
        source: where the original URDF was read from.
    """

    urdf: str
    joints: tuple[JointInfo, ...]
    mass_kg: float
    camera_top: tuple[tuple[float, float, float], tuple[float, float, float]]
    sole: tuple[float, float, float]
    source: str

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def collision_links(self) -> tuple[str, ...]:
        """Links that carry collision shapes."""
        return tuple(_SHAPES)


def qibullet_urdf_path() -> Path:
    """The path of ``nao.urdf`` inside the installed qibullet package, found without importing it.

    Raises:
        ModelError: qibullet is not installed.
    """
    # find_spec does not execute qibullet/__init__.py (which imports its simulation manager)
    spec = importlib.util.find_spec("qibullet")
    if spec is None or not spec.submodule_search_locations:
        raise ModelError(
            "the NAO model needs qibullet's nao.urdf: install the twin extra "
            "(pip install 'm2hri-edge[twin]', which pins qibullet==1.4.6)"
        )
    path = Path(next(iter(spec.submodule_search_locations))) / "robot_data" / "nao.urdf"
    if not path.is_file():
        raise ModelError(f"qibullet is installed but {path} is missing")
    return path


def _floats(text: str | None, n: int = 3) -> tuple[float, ...]:
    if not text:
        return (0.0,) * n
    values = tuple(float(v) for v in text.split())
    if len(values) != n:
        raise ModelError(f"expected {n} numbers in URDF attribute, got {text!r}")
    return values


def _fmt(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _geometry_xml(kind: str, dims: tuple[float, ...], grow: float) -> tuple[str, tuple[float, float, float]]:
    """URDF geometry element and the rpy that aligns it."""
    if kind == "box":
        size = tuple(2 * (d + grow) for d in dims)
        return f'<box size="{_fmt(size)}"/>', (0.0, 0.0, 0.0)
    if kind == "sphere":
        return f'<sphere radius="{dims[0] + grow:.6g}"/>', (0.0, 0.0, 0.0)
    radius, half = dims
    # PyBullet reads <capsule> (radius, length of the straight part) along the shape's z axis
    xml = f'<capsule radius="{radius + grow:.6g}" length="{2 * half:.6g}"/>'
    return xml, ((0.0, math.pi / 2, 0.0) if kind == "capsule_x" else (0.0, 0.0, 0.0))


def _shape_elements(link: str) -> str:
    parts: list[str] = []
    for tag, table, grow in (
        ("collision", _SHAPES, 0.0),
        ("visual", _SHAPES, _VISUAL_GROW_M),
        ("visual", _VISUAL_ONLY, 0.0),
    ):
        for kind, xyz, dims in table.get(link, []):
            geom, rpy = _geometry_xml(kind, dims, grow)
            material = '<material name="body"/>' if tag == "visual" else ""
            parts.append(
                f'<{tag}><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
                f'<geometry>{geom}</geometry>{material}</{tag}>'
            )
    return "".join(parts)


@functools.lru_cache(maxsize=2)
def load_description(path: str | None = None) -> NaoDescription:
    """Parses qibullet's ``nao.urdf`` (or ``path``) and derives the primitive-shape model. Cached.

    Raises:
        ModelError: the file is missing or lacks an expected joint or frame.
    """
    src = Path(path) if path else qibullet_urdf_path()
    try:
        root = ET.parse(src).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ModelError(f"{src}: cannot read the NAO URDF: {exc}") from None
    links = {link.get("name"): link for link in root.findall("link")}
    joints_xml = root.findall("joint")
    missing = [name for name in _KEPT_LINKS if name not in links]
    if missing:
        raise ModelError(f"{src}: links {missing} are missing; is this NAO's URDF?")

    out = [
        '<?xml version="1.0"?>',
        "<!-- Derived at run time from qibullet's nao.urdf (Apache-2.0, SoftBank Robotics Europe):",
        "     kinematic tree, limits and masses kept; meshes replaced by primitive shapes. -->",
        '<robot name="nao_v6_primitive">',
        '<material name="body"><color rgba="0.92 0.92 0.90 1"/></material>',
    ]
    link_xml, total = _link_elements(links, _folded_masses(links, joints_xml))
    joints, joint_xml, camera, sole = _joint_elements(joints_xml)
    out += link_xml + joint_xml
    out.append("</robot>")
    if camera is None or sole is None:
        raise ModelError(f"{src}: the CameraTop or LLeg effector frame is missing")
    if len(joints) != len(_KEPT_LINKS) - 1:
        raise ModelError(f"{src}: expected {len(_KEPT_LINKS) - 1} body joints, found {len(joints)}")
    return NaoDescription(
        urdf="\n".join(out),
        joints=tuple(joints),
        mass_kg=total,
        camera_top=(camera[0], camera[1]),
        sole=sole,
        source=str(src),
    )


def _folded_masses(links: dict[str, ET.Element], joints_xml: list[ET.Element]) -> dict[str, float]:
    """The mass of every dropped link, added to its nearest kept ancestor so the total stays right."""
    parent_of = {j.find("child").get("link"): j.find("parent").get("link") for j in joints_xml}
    extra_mass: dict[str, float] = {}
    for name, link in links.items():
        if name in _KEPT_LINKS:
            continue
        inertial = link.find("inertial")
        mass = float(inertial.find("mass").get("value")) if inertial is not None else 0.0
        ancestor = parent_of.get(name)
        while ancestor is not None and ancestor not in _KEPT_LINKS:
            ancestor = parent_of.get(ancestor)
        if ancestor is not None:
            extra_mass[ancestor] = extra_mass.get(ancestor, 0.0) + mass
    return extra_mass


def _link_elements(links: dict[str, ET.Element], extra_mass: dict[str, float]) -> tuple[list[str], float]:
    """The kept links' URDF elements (inertia with the folded mass, primitive shapes) and their total mass."""
    out: list[str] = []
    total = 0.0
    for name in _KEPT_LINKS:
        inertial = links[name].find("inertial")
        mass = extra_mass.get(name, 0.0)
        inertial_xml = ""
        if inertial is not None:
            mass += float(inertial.find("mass").get("value"))
            origin = inertial.find("origin")
            xyz = origin.get("xyz") if origin is not None else "0 0 0"
            inertia = inertial.find("inertia")
            attrs = " ".join(f'{k}="{inertia.get(k)}"' for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
            inertial_xml = (f'<inertial><origin xyz="{xyz}" rpy="0 0 0"/><mass value="{mass:.8g}"/>'
                            f'<inertia {attrs}/></inertial>')
        total += mass
        out.append(f'<link name="{name}">{inertial_xml}{_shape_elements(name)}</link>')
    return out, total


_Frame = tuple[tuple[float, ...], tuple[float, ...]]


def _joint_elements(
    joints_xml: list[ET.Element],
) -> tuple[list[JointInfo], list[str], _Frame | None, tuple[float, ...] | None]:
    """The body joints (revolute, between kept links) with their URDF elements, the top camera's frame
    (xyz, rpy) and the left sole's offset, both None when the file lacks them."""
    joints: list[JointInfo] = []
    out: list[str] = []
    camera: _Frame | None = None
    sole: tuple[float, ...] | None = None
    for j in joints_xml:
        parent, child = j.find("parent").get("link"), j.find("child").get("link")
        origin = j.find("origin")
        xyz = _floats(origin.get("xyz")) if origin is not None else (0.0, 0.0, 0.0)
        rpy = _floats(origin.get("rpy")) if origin is not None else (0.0, 0.0, 0.0)
        if j.get("name") == "CameraTop_sensor_fixedjoint":
            camera = (xyz, rpy)
        if j.get("name") == "LLeg_effector_fixedjoint":
            sole = xyz
        if parent not in _KEPT_LINKS or child not in _KEPT_LINKS or j.get("type") != "revolute":
            continue
        limit = j.find("limit")
        info = JointInfo(
            name=j.get("name"),
            parent=parent,
            child=child,
            lower_rad=float(limit.get("lower")),
            upper_rad=float(limit.get("upper")),
            velocity_rad_s=float(limit.get("velocity")),
            effort_nm=float(limit.get("effort")),
        )
        joints.append(info)
        out.append(
            f'<joint name="{info.name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/><axis xyz="{j.find("axis").get("xyz")}"/>'
            f'<limit lower="{info.lower_rad}" upper="{info.upper_rad}" velocity="{info.velocity_rad_s}" '
            f'effort="{info.effort_nm}"/></joint>'
        )
    return joints, out, camera, sole
