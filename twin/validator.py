"""The safety check every embodied action passes before it reaches a robot: a pure function.

``validate(action, state, limits, world)`` reads nothing but its arguments and changes nothing a caller can
see (it moves the World's off-scene probe body to compute kinematics). It is used by the twin gate before
the bridge and again by nao_client beside the robot. Rejections carry reason codes the planner can act on:

==================  =====================================================================================
bad_params          missing or unknown parameters, or the action is not a {"name", "params"} mapping
bad_type            a parameter has the wrong type (booleans are not numbers)
not_finite          NaN or infinity
bad_value           a number outside its static range (e.g. a head move shorter than 0.2 s)
bad_text            empty, too long or control characters in speech
unknown_action      not one of speak, gesture, posture, head, walk_to, turn
unknown_gesture     not in the gesture library
unknown_posture     not in the posture library
wrong_posture       the action needs a standing robot
joint_limit         a joint leaves its range
head_coupling       HeadPitch outside the range NAOqi allows at that HeadYaw
velocity_limit      a joint would move faster than its limit
self_collision      two non-adjacent links come closer than the margin
balance             the centre of mass leaves the support polygon (or the feet are not flat)
walk_limit          a walk or turn longer than one command may be
out_of_room         the swept footprint leaves the room
collision_robot     the swept footprint meets another robot
collision_user      the swept footprint enters the user's personal space
==================  =====================================================================================
"""

from __future__ import annotations

import math
import unicodedata
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from twin.contacts import ground_frame, rigid_inverse, seated_contacts
from twin.library import Gesture
from twin.limits import ACTION_BOUNDS, Limits
from twin.model import sole_corners
from twin.state import KEEP, RobotState
from twin.trajectory import (
    Trajectory,
    gesture_trajectory,
    head_trajectory,
    posture_trajectory,
    to_mapping,
    to_vector,
)

if TYPE_CHECKING:
    from twin.world import World

ACTIONS = ("speak", "gesture", "posture", "head", "walk_to", "turn")
# every reason code a verdict can carry (the table above)
REASONS = frozenset({
    "bad_params", "bad_type", "not_finite", "bad_value", "bad_text", "unknown_action", "unknown_gesture",
    "unknown_posture", "wrong_posture", "joint_limit", "head_coupling", "velocity_limit", "self_collision",
    "balance", "walk_limit", "out_of_room", "collision_robot", "collision_user",
})
# parameter name -> (kind, required, default)
_PARAMS: dict[str, dict[str, tuple[str, bool, Any]]] = {
    "speak": {"text": ("str", True, None)},
    "gesture": {"name": ("str", True, None)},
    "posture": {"name": ("str", True, None)},
    "head": {
        "yaw_rad": ("num", True, None),
        "pitch_rad": ("num", True, None),
        "duration_s": ("num", False, 1.0),
    },
    "walk_to": {"x_m": ("num", True, None), "y_m": ("num", True, None), "theta_rad": ("num", False, 0.0)},
    "turn": {"angle_rad": ("num", True, None)},
}
_RANGE_REASON = {"head": {"yaw_rad": "joint_limit", "pitch_rad": "joint_limit", "duration_s": "bad_value"}}
_FLAT_TILT_RAD = 0.05
_FLAT_HEIGHT_M = 0.01
_TOL = 1e-6
_SOLE_CORNERS = np.hstack([sole_corners(), np.ones((4, 1))])


@dataclass(frozen=True)
class Verdict:
    """The validator's answer.

    Attributes:
        accepted: True when every check passed.
        reasons: reason codes of the failed checks, most important first (empty when accepted).
        detail: what was wrong, in words the planner (or a person) can act on.
        end_state: the robot's state after the action (accepted actions only).
        duration_s: how long the action takes.
    """

    accepted: bool
    reasons: tuple[str, ...] = ()
    detail: str = ""
    end_state: RobotState | None = field(default=None, compare=False)
    duration_s: float = 0.0
    trajectory: Trajectory | None = field(default=None, compare=False, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "accepted": self.accepted,
            "reasons": list(self.reasons),
            "detail": self.detail,
            "duration_s": self.duration_s,
        }


class _Problems:
    """Collects (reason, detail) pairs, one detail per reason."""

    def __init__(self) -> None:
        self.items: dict[str, str] = {}

    def add(self, reason: str, detail: str) -> None:
        self.items.setdefault(reason, detail)

    def __bool__(self) -> bool:
        return bool(self.items)

    def verdict(self) -> Verdict:
        return Verdict(False, tuple(self.items), "; ".join(self.items.values()))


def _reject(reason: str, detail: str) -> Verdict:
    return Verdict(False, (reason,), detail)


def _show(value: Any, limit: int = 40) -> str:
    """A short repr that cannot fail: huge integers are not turned into digits (int -> str is limited)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        return f"an integer of {value.bit_length()} bits"
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a hostile __repr__ must not crash the safety check
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _check_number(name: str, key: str, value: Any) -> tuple[float, Verdict | None]:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return 0.0, _reject(
            "bad_type", f"{name}.{key} must be a number, got {type(value).__name__} {_show(value)}"
        )
    bounds = ACTION_BOUNDS.get(name, {}).get(key)
    reason = _RANGE_REASON.get(name, {}).get(key, "walk_limit" if bounds else "bad_value")
    allowed = f"; allowed {bounds[0]:g}..{bounds[1]:g}" if bounds else ""
    try:
        number = float(value)
    except OverflowError:
        # an int beyond float range is finite but no parameter can be that large
        return 0.0, _reject(reason, f"{name}.{key} is {_show(value)}, too large for any parameter{allowed}")
    if not math.isfinite(number):
        return 0.0, _reject("not_finite", f"{name}.{key} must be finite, got {_show(value)}")
    if bounds is not None and not (bounds[0] - _TOL <= number <= bounds[1] + _TOL):
        return 0.0, _reject(reason, f"{name}.{key}={number:g} is outside {bounds[0]:g}..{bounds[1]:g}")
    return number, None


def _check_params(name: str, params: Any) -> tuple[dict[str, Any], Verdict | None]:
    spec = _PARAMS[name]
    if not isinstance(params, Mapping):
        return {}, _reject("bad_params", f"{name}: params must be a mapping, got {type(params).__name__}")
    unknown = sorted(_show(k) for k in params if k not in spec)
    if unknown:
        return {}, _reject(
            "bad_params", f"{name}: unknown parameter {unknown[0]}; {name} takes {', '.join(spec)}"
        )
    out: dict[str, Any] = {}
    for key, (kind, required, default) in spec.items():
        if key not in params:
            if required:
                return {}, _reject(
                    "bad_params", f"{name}: missing parameter {key!r}; {name} takes {', '.join(spec)}"
                )
            out[key] = default
            continue
        value = params[key]
        if kind == "str":
            if not isinstance(value, str):
                return {}, _reject("bad_type", f"{name}.{key} must be a string, got {type(value).__name__}")
        else:
            number, problem = _check_number(name, key, value)
            if problem is not None:
                return {}, problem
            value = number
        out[key] = value
    return out, None


def validate(action: Mapping[str, Any], state: RobotState, limits: Limits, world: World) -> Verdict:
    """Checks one action for one robot in its current state.

    Args:
        action: {"name": str, "params": {...}} as on the wire.
        state: the robot's state before the action.
        limits: what may not be exceeded.
        world: the room, the other robots, the user and the behaviour library.

    Returns:
        A :class:`Verdict`; ``end_state`` is the state the action leaves when accepted.
    """
    if not isinstance(action, Mapping):
        return _reject(
            "bad_params", f"an action must be a mapping with name and params, got {type(action).__name__}"
        )
    name = action.get("name")
    if not isinstance(name, str):
        return _reject("bad_type", f"action name must be a string, got {type(name).__name__}")
    if name not in ACTIONS:
        return _reject("unknown_action", f"unknown action {_show(name)}; actions are {', '.join(ACTIONS)}")
    params, problem = _check_params(name, action.get("params", {}))
    if problem is not None:
        return problem
    if name == "speak":
        return _check_speech(params["text"], state, limits)
    if name in ("walk_to", "turn"):
        return _check_locomotion(name, params, state, limits, world)
    behaviours = world.behaviours
    start = to_vector(state.joints)
    max_speed = np.array([limits.joint_velocity[j] for j in limits.joint_names]) * limits.velocity_scale
    if name == "gesture":
        gesture = behaviours.gestures.get(params["name"])
        if gesture is None:
            return _reject(
                "unknown_gesture",
                f"unknown gesture {_show(params['name'])}; "
                f"gestures are {', '.join(sorted(behaviours.gestures))}",
            )
        return validate_gesture(gesture, state, limits, world)
    if name == "posture":
        goal = params["name"]
        if goal not in behaviours.postures:
            return _reject(
                "unknown_posture",
                f"unknown posture {_show(goal)}; postures are {', '.join(sorted(behaviours.postures))}",
            )
        try:
            traj = posture_trajectory(behaviours, start, state.posture, goal, max_speed)
        except KeyError as exc:
            return _reject("unknown_posture", str(exc.args[0]))
        return check_trajectory(traj, state, limits, world, posture=goal, what=f"posture {goal}")
    # head
    yaw, pitch, duration = params["yaw_rad"], params["pitch_rad"], params["duration_s"]
    lo, hi = limits.head_pitch_range(yaw)
    if not lo - _TOL <= pitch <= hi + _TOL:
        return _reject(
            "head_coupling",
            f"head: pitch {pitch:.3f} rad is not allowed at yaw {yaw:.3f} rad (allowed {lo:.3f}..{hi:.3f})",
        )
    traj = head_trajectory(start, yaw, pitch, duration)
    return check_trajectory(traj, state, limits, world, what="head")


def validate_gesture(gesture: Gesture, state: RobotState, limits: Limits, world: World) -> Verdict:
    """Checks a gesture object (from the library or built by hand) from ``state``."""
    if gesture.requires == "standing" and not _standing(state, world):
        return _reject("wrong_posture", f"gesture {gesture.name} {_needs_standing(state, world)}")
    max_speed = np.array([limits.joint_velocity[j] for j in limits.joint_names]) * limits.velocity_scale
    traj = gesture_trajectory(gesture, to_vector(state.joints), approach_speed=max_speed)
    support = (
        world.behaviours.postures[state.posture].support  # type: ignore[index]  # checked by `in` below
        if state.posture in world.behaviours.postures
        else "feet"
    )
    traj = Trajectory(traj.times, traj.q, (support,) * (len(traj.times) - 1))
    return check_trajectory(traj, state, limits, world, what=f"gesture {gesture.name}")


def _standing(state: RobotState, world: World) -> bool:
    posture = world.behaviours.postures.get(state.posture or "")
    return posture is not None and posture.standing


def _needs_standing(state: RobotState, world: World) -> str:
    """Why a standing-only action is refused, and which posture action comes first."""
    postures = world.behaviours.postures
    upright = [n for n, p in postures.items() if p.standing]
    first = "StandInit" if "StandInit" in upright else (upright[0] if upright else None)
    hint = f"; send posture {first} first" if first else "; the library has no standing posture"
    where = state.posture if state.posture is not None else "no known posture"
    return f"needs a standing robot; it is in {where}{hint}"


def check_trajectory(
    traj: Trajectory,
    state: RobotState,
    limits: Limits,
    world: World,
    posture: str | None = KEEP,
    what: str = "trajectory",
) -> Verdict:
    """Joint, coupling, velocity, self-collision and balance checks along a trajectory.

    Args:
        posture: the posture name the trajectory ends in (default: keep the state's posture).
    """
    problems = _Problems()
    if not np.all(np.isfinite(traj.q)) or not np.all(np.isfinite(traj.times)):
        return _reject("not_finite", f"{what}: the trajectory contains NaN or infinity")
    names = limits.joint_names
    lower = np.array([limits.joint_range[j][0] for j in names])
    upper = np.array([limits.joint_range[j][1] for j in names])
    # the smooth segments are monotone, so the extremes of each joint are at keyframes
    over = (traj.q < lower - _TOL) | (traj.q > upper + _TOL)
    if over.any():
        k, j = map(int, np.argwhere(over)[0])
        problems.add(
            "joint_limit",
            f"{what}: {names[j]}={traj.q[k, j]:.3f} rad at t={traj.times[k]:.2f} s is outside "
            f"{lower[j]:.3f}..{upper[j]:.3f}",
        )
    # NAO drives both HipYawPitch joints with one motor
    lhyp, rhyp = names.index("LHipYawPitch"), names.index("RHipYawPitch")
    split = np.abs(traj.q[:, lhyp] - traj.q[:, rhyp]) > 1e-3
    if split.any():
        k = int(np.flatnonzero(split)[0])
        problems.add(
            "joint_limit",
            f"{what}: LHipYawPitch ({traj.q[k, lhyp]:.3f}) and RHipYawPitch ({traj.q[k, rhyp]:.3f}) "
            "differ at "
            f"t={traj.times[k]:.2f} s; NAO moves them with one motor",
        )
    speed = traj.segment_peak_speed()
    max_speed = np.array([limits.joint_velocity[j] for j in names]) * limits.velocity_scale
    fast = speed > max_speed + _TOL
    if fast.any():
        s, j = map(int, np.argwhere(fast)[0])
        problems.add(
            "velocity_limit",
            f"{what}: {names[j]} would move at {speed[s, j]:.2f} rad/s between t={traj.times[s]:.2f} and "
            f"{traj.times[s + 1]:.2f} s (limit {max_speed[j]:.2f}); slow the move down",
        )
    breach = head_coupling_breach(traj, limits, names)
    if breach:
        problems.add("head_coupling", f"{what}: {breach}")
    times, qs, supports = traj.samples(limits.sample_dt_s)
    probe = world.probe(qs)
    hit = np.flatnonzero(probe.min_distance < limits.self_collision_margin_m)
    if hit.size:
        k = int(hit[0])
        a, b = probe.pair[k] or ("?", "?")
        problems.add(
            "self_collision",
            f"{what}: {a} and {b} come within {probe.min_distance[k] * 1000:.0f} mm at t={times[k]:.2f} s",
        )
    hulls: dict[bytes, Edges] = {}
    for k, support in enumerate(supports):
        margin, why = support_margin(probe.com[k], probe.soles[k], support, hulls)
        if margin < limits.balance_margin_m:
            problems.add(
                "balance",
                f"{what}: {why or 'centre of mass leaves the support polygon'} at t={times[k]:.2f} s",
            )
            break
    if problems:
        return problems.verdict()
    end = state.with_joints(to_mapping(traj.final), posture=posture)
    return Verdict(True, (), f"{what}: ok", end, traj.duration_s, traj)


def head_coupling_breach(traj: Trajectory, limits: Limits, names: tuple[str, ...] | None = None) -> str:
    """Where the head leaves NAOqi's coupled range along ``traj``, exactly; "" when it never does.

    Every segment moves all joints along one straight line in joint space (one shared ease-in/out), and
    the coupled limits are piecewise linear in HeadYaw, so the margin along a segment is piecewise linear
    too: its minimum lies at an end or where the yaw crosses a table row. Checking those points misses
    nothing, however fast the move (sampling by time cut through the table's corners between samples).
    """
    names = names or limits.joint_names
    yaw_i, pitch_i = names.index("HeadYaw"), names.index("HeadPitch")
    rows = [row[0] for row in limits.head_coupling]
    for i in range(len(traj.times) - 1):
        (y0, p0), (y1, p1) = traj.q[i, [yaw_i, pitch_i]], traj.q[i + 1, [yaw_i, pitch_i]]
        lo_y, hi_y = min(y0, y1), max(y0, y1)
        fractions = [0.0, 1.0] + [(r - y0) / (y1 - y0) for r in rows if lo_y < r < hi_y]
        worst: tuple[float, float, float, float] | None = None
        for f in fractions:
            yaw, pitch = y0 + f * (y1 - y0), p0 + f * (p1 - p0)
            lo, hi = limits.head_pitch_range(yaw)
            over = max(lo - pitch, pitch - hi)
            if over > _TOL and (worst is None or over > worst[0]):
                worst = (over, f, yaw, pitch)
        if worst is not None:
            over, f, yaw, pitch = worst
            # invert the ease-in/out 3u^2 - 2u^3 = f to report the time
            u = 0.5 - math.sin(math.asin(1.0 - 2.0 * f) / 3.0)
            t = float(traj.times[i] + u * (traj.times[i + 1] - traj.times[i]))
            lo, hi = limits.head_pitch_range(yaw)
            return (
                f"HeadPitch {pitch:.3f} rad at HeadYaw {yaw:.3f} rad (t={t:.2f} s) is outside "
                f"{lo:.3f}..{hi:.3f} "
                f"by {over:.3f} rad"
            )
    return ""


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of 2-D points (Andrew's monotone chain)."""
    pts = sorted(map(tuple, np.round(points, 9)))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o: tuple[float, ...], a: tuple[float, ...], b: tuple[float, ...]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, ...]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, ...]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


Edges = tuple[np.ndarray, np.ndarray]


def polygon_edges(hull: np.ndarray) -> Edges:
    """Start points and inward unit normals of a convex CCW polygon's edges."""
    edge = np.roll(hull, -1, axis=0) - hull
    normal = np.stack([-edge[:, 1], edge[:, 0]], axis=1) / np.linalg.norm(edge, axis=1)[:, None]
    return hull, normal


def polygon_margin(point: np.ndarray, hull: np.ndarray | Edges) -> float:
    """Signed distance from ``point`` to the edges of a convex CCW polygon (positive inside)."""
    a, normal = hull if isinstance(hull, tuple) else polygon_edges(hull)
    return float(np.min(((point[0] - a[:, 0]) * normal[:, 0]) + ((point[1] - a[:, 1]) * normal[:, 1])))


def support_margin(
    com: np.ndarray, soles: np.ndarray, support: str, hulls: dict[bytes, Edges] | None = None
) -> tuple[float, str]:
    """How far the centre of mass is inside the support polygon (metres; negative outside).

    Args:
        com: centre of mass in the torso frame.
        soles: (2, 4, 4) sole frames in the torso frame.
        support: "feet" (both soles flat on the floor) or "seated" (seat and heels).
        hulls: a cache of support polygons by foot placement; while the legs hold still (an arm gesture)
            every sample has the same polygon.
    """
    if support == "feet":
        g_inv = rigid_inverse(ground_frame(soles))
        rel = g_inv @ soles[1]
        tilt = math.acos(max(-1.0, min(1.0, rel[2, 2])))
        if tilt > _FLAT_TILT_RAD or abs(rel[2, 3]) > _FLAT_HEIGHT_M:
            return (
                -1.0,
                f"the feet are not both flat on the floor (tilt {tilt:.2f} rad, "
                f"step {rel[2, 3] * 1000:.0f} mm)",
            )
        com_xy = (g_inv[:3, :3] @ com + g_inv[:3, 3])[:2]
        key = b"f" + np.round(rel, 5).tobytes()
        hull = hulls.get(key) if hulls is not None else None
        if hull is None:
            # in the ground frame the polygon depends only on where the right foot is relative to the left
            g = g_inv @ soles[0]
            pts = np.vstack([(g @ _SOLE_CORNERS.T).T[:, :2], (rel @ _SOLE_CORNERS.T).T[:, :2]])
            hull = polygon_edges(convex_hull(pts))
            if hulls is not None:
                hulls[key] = hull
        return polygon_margin(com_xy, hull), ""
    # sitting or sitting down: the seat and the feet share the weight. The footprint of both, seen along
    # the torso's vertical axis, is the support polygon: an approximation that holds while the torso stays
    # near upright, which every seated posture and transition in the library keeps
    seat, feet = seated_contacts(soles)
    key = b"s" + np.round(soles, 5).tobytes()
    hull = hulls.get(key) if hulls is not None else None
    if hull is None:
        hull = polygon_edges(convex_hull(np.vstack([seat, feet])[:, :2]))
        if hulls is not None:
            hulls[key] = hull
    return polygon_margin(com[:2], hull), ""


def _check_speech(text: str, state: RobotState, limits: Limits) -> Verdict:
    if not text.strip():
        return _reject("bad_text", "speak: text is empty")
    if len(text) > limits.max_speech_chars:
        return _reject(
            "bad_text", f"speak: text has {len(text)} characters; at most {limits.max_speech_chars}"
        )
    bad = [ch for ch in text if unicodedata.category(ch) in ("Cc", "Cs", "Co") and ch not in "\n\t"]
    if bad:
        return _reject("bad_text", f"speak: text contains control character {bad[0]!r}")
    # about 2.5 words per second, the pace of NAO's default voice
    return Verdict(True, (), "speak: ok", state, max(0.5, len(text.split()) / 2.5))


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    denom = float(ab @ ab)
    u = 0.0 if denom == 0.0 else float(np.clip((p - a) @ ab / denom, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + u * ab)))


def _check_locomotion(
    name: str, params: dict[str, Any], state: RobotState, limits: Limits, world: World
) -> Verdict:
    if not _standing(state, world):
        # moveTo from a squat or a seat would first stand the robot up, a move this check never saw
        return _reject("wrong_posture", f"{name} {_needs_standing(state, world)}")
    x, y, th = state.pose
    if name == "turn":
        dx = dy = 0.0
        dth = params["angle_rad"]
    else:
        dx, dy, dth = params["x_m"], params["y_m"], params["theta_rad"]
    distance = math.hypot(dx, dy)
    problems = _Problems()
    if distance > limits.max_walk_m + _TOL:
        problems.add(
            "walk_limit", f"{name}: {distance:.2f} m in one command; at most {limits.max_walk_m:.2f} m"
        )
    # the walk shifts weight from foot to foot: start from a posture with room to spare
    probe = world.probe(to_vector(state.joints)[None, :], check_pairs=False)
    support = world.behaviours.postures[state.posture].support  # type: ignore[index]
    margin, why = support_margin(probe.com[0], probe.soles[0], support)
    if margin < limits.walk_balance_margin_m:
        problems.add(
            "balance",
            f"{name}: {why or f'the centre of mass is {margin * 1000:.0f} mm inside the feet'}; "
            "walking needs "
            f"{limits.walk_balance_margin_m * 1000:.0f} mm (lower the arms first)",
        )
    start = np.array([x, y])
    goal = start + np.array([math.cos(th) * dx - math.sin(th) * dy, math.sin(th) * dx + math.cos(th) * dy])
    r = limits.robot_radius_m
    half_w, half_d = world.room_m[0] / 2 - limits.wall_margin_m, world.room_m[1] / 2 - limits.wall_margin_m
    for px, py in (start, goal):
        if abs(px) + r > half_w + _TOL or abs(py) + r > half_d + _TOL:
            problems.add(
                "out_of_room",
                f"{name}: the path to ({goal[0]:.2f}, {goal[1]:.2f}) leaves the {world.room_m[0]:g} x "
                f"{world.room_m[1]:g} m room (keeping {limits.wall_margin_m:.2f} m from the walls)",
            )
            break
    for other, pose in world.others(state.robot_id).items():
        centre = np.array(pose[:2])
        need = 2 * r + limits.robot_clearance_m
        swept = _segment_distance(centre, start, goal)
        if swept < need - _TOL and swept < float(np.linalg.norm(centre - start)) - _TOL:
            problems.add(
                "collision_robot",
                f"{name}: the path passes {swept:.2f} m from robot {other} (needs {need:.2f} m)",
            )
    if world.user is not None:
        centre = np.array(world.user.pose[:2])
        need = r + limits.user_radius_m + limits.personal_space_m
        swept = _segment_distance(centre, start, goal)
        if swept < need - _TOL and swept < float(np.linalg.norm(centre - start)) - _TOL:
            problems.add(
                "collision_user",
                f"{name}: the path passes {swept:.2f} m from the user (needs {need:.2f} m of personal space)",
            )
    if problems:
        return problems.verdict()
    duration = distance / limits.walk_speed_mps + abs(dth) / limits.turn_speed_rad_s
    end = state.with_pose((float(goal[0]), float(goal[1]), th + dth))
    return Verdict(True, (), f"{name}: ok", end, max(duration, 0.1))
