"""The twin's world: a room, two (or more) NAO robots, the user, and one PyBullet client that serves them all.

A :class:`World` owns its own PyBullet DIRECT client (no GUI). One extra NAO body, the *probe*, stands far
outside the room: the validator moves it through a trajectory's samples to get forward kinematics, the
centre of mass and closest points between links, so validating never reloads a model. The scene bodies (the
visible robots, the user with a face photo, the floor and walls) are built on the first render only, so a
validation-only World (nao_client's) stays small. Close the World (or use it as a context manager) to
disconnect its client.
"""

from __future__ import annotations

import math
import os
import tempfile
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Protocol

import numpy as np

from twin.contacts import base_in_ground
from twin.library import NAO_JOINTS, Behaviours, load_behaviours
from twin.limits import Limits, default_limits
from twin.model import NaoDescription, load_description
from twin.scene import build_room, build_user, trim_rgba
from twin.state import RobotState
from twin.transforms import matrix_to_quat, pose_matrix, quat_to_matrix

# the probe stands this far away so it never meets the scene in a closest-point query or a camera view
_PROBE_BASE = (500.0, 500.0, 1.0)
# NAO V6 top camera: 67.4 deg diagonal field, 56.3 x 43.7 deg (horizontal x vertical)
CAMERA_VFOV_DEG = 43.7


@dataclass(frozen=True)
class UserSpec:
    """Where the user is and how tall: (x_m, y_m, theta_rad) with theta the direction the face looks."""

    pose: tuple[float, float, float] = (1.2, 0.0, math.pi)
    face_height_m: float = 1.2
    # people look down at a 58 cm robot; the face plane tilts by this much (radians)
    look_down_rad: float = 0.45


@dataclass(frozen=True)
class ProbeResult:
    """Kinematics of a batch of joint vectors, all in the torso (base) frame.

    Attributes:
        com: (n, 3) centre of mass.
        soles: (n, 2, 4, 4) homogeneous transforms of the left and right sole frames.
        min_distance: (n,) smallest closest distance between non-adjacent links (inf when none within range).
        pair: for each sample, the (link, link) names of that closest pair, or None.
    """

    com: np.ndarray
    soles: np.ndarray
    min_distance: np.ndarray
    pair: tuple[tuple[str, str] | None, ...]


class World:
    """A room with robots and a user, backed by one PyBullet DIRECT client.

    Args:
        room_m: (width along x, depth along y); the room is centred on the origin.
        robots: robot_id -> (x_m, y_m, theta_rad).
        user: where the user is (None: an empty room).
        behaviours: the gesture/posture library (default: the shipped one).
        limits: the limits (default: NAO V6's).
        initial_posture: the posture every robot starts in.
        gaze_at_user: start each robot with its head turned to the user's face, as NAO's basic awareness does.
    """

    def __init__(
        self,
        room_m: tuple[float, float] = (6.0, 6.0),
        robots: Mapping[str, tuple[float, float, float]] | None = None,
        user: UserSpec | None = UserSpec(),
        behaviours: Behaviours | None = None,
        limits: Limits | None = None,
        initial_posture: str = "StandInit",
        gaze_at_user: bool = True,
    ) -> None:
        import pybullet as pb  # the twin extra; imported here so twin.library/limits work without it

        if len(room_m) != 2 or min(room_m) <= 0:
            raise ValueError(f"room_m must be two positive sizes, got {room_m!r}")
        self._pb = pb
        self.room_m = (float(room_m[0]), float(room_m[1]))
        self.user = user
        self.behaviours = behaviours or load_behaviours()
        self.limits = limits or default_limits()
        self.description: NaoDescription = load_description()
        if self.description.joint_names != NAO_JOINTS:
            raise RuntimeError(f"NAO model joints {self.description.joint_names} differ from the library's")
        self.lock = threading.RLock()
        self._closed = True  # until the client exists: close() and __del__ have nothing to release
        self._urdf_path = ""
        self._client = pb.connect(pb.DIRECT)
        self._closed = False
        try:
            self._setup(robots or {}, initial_posture, gaze_at_user)
        except BaseException:
            self.close()
            raise

    def _setup(
        self, robots: Mapping[str, tuple[float, float, float]], initial_posture: str, gaze_at_user: bool
    ) -> None:
        pb = self._pb
        self._urdf_path = self._write_urdf()
        self._probe = self._load_nao(_PROBE_BASE)
        self._link_index = {
            pb.getJointInfo(self._probe, i, physicsClientId=self._client)[12].decode(): i
            for i in range(pb.getNumJoints(self._probe, physicsClientId=self._client))
        }
        self._link_index["torso"] = -1
        self._masses = np.array(
            [
                pb.getDynamicsInfo(self._probe, i, physicsClientId=self._client)[0]
                for i in range(-1, len(NAO_JOINTS))
            ]
        )
        base_inertial = np.array(pb.getDynamicsInfo(self._probe, -1, physicsClientId=self._client)[3])
        # base link frame origin (the torso frame) in world coordinates; the probe never rotates
        self._probe_origin = np.array(_PROBE_BASE) - base_inertial
        self._pairs = self._collision_pairs()
        self._states: dict[str, RobotState] = {}
        self._scene: dict[str, int] | None = None
        for robot_id, pose in robots.items():
            # a pose is (x_m, y_m, theta_rad); tuple() of it is typed tuple[float, ...]
            state = RobotState.in_posture(
                robot_id, self.behaviours, initial_posture, tuple(pose)  # type: ignore[arg-type]
            )
            if gaze_at_user and self.user is not None:
                state = state.with_joints(self.gaze_joints(state))
            self._states[robot_id] = state

    # -- lifecycle -------------------------------------------------------------------------------

    def close(self) -> None:
        """Disconnects the PyBullet client; the World cannot be used afterwards."""
        with self.lock:
            if not self._closed:
                self._closed = True
                try:
                    self._pb.disconnect(physicsClientId=self._client)
                finally:
                    if self._urdf_path:
                        try:
                            os.unlink(self._urdf_path)
                        except OSError:
                            pass

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # a forgotten close must not leak a physics server
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown may have removed modules
            pass

    @property
    def client_id(self) -> int:
        return self._client

    def _write_urdf(self) -> str:
        # PyBullet loads URDF from a path only; the derived model lives in a temp file while this World does
        fd, path = tempfile.mkstemp(prefix="m2hri_nao_", suffix=".urdf")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(self.description.urdf)
        return path

    def _load_nao(self, base: tuple[float, float, float]) -> int:
        pb = self._pb
        return pb.loadURDF(
            self._urdf_path, basePosition=base, useFixedBase=True, physicsClientId=self._client
        )

    def _collision_pairs(self) -> tuple[tuple[int, int, str, str], ...]:
        """Non-adjacent pairs of links with collision shapes.

        Two shaped links are adjacent when only shapeless links (joint housings such as the shoulder or the
        pelvis) lie between them in the tree: their shapes meet at the joint by design.
        """
        shaped = set(self.description.collision_links)
        parent = {j.child: j.parent for j in self.description.joints}

        def shaped_ancestor(link: str) -> str | None:
            node = parent.get(link)
            while node is not None and node not in shaped:
                node = parent.get(node)
            return node

        def chain(link: str) -> list[str]:
            out = [link]
            while out[-1] in parent:
                out.append(parent[out[-1]])
            return out

        adjacent = {frozenset((link, a)) for link in shaped if (a := shaped_ancestor(link)) is not None}
        names = sorted(shaped)
        pairs = []
        joints = []
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                if frozenset((a, b)) not in adjacent:
                    pairs.append((self._link_index[a], self._link_index[b], a, b))
                    # the joints between the two links: only they change the pair's relative pose
                    ca, cb = chain(a), chain(b)
                    between = set(ca).symmetric_difference(cb)
                    joints.append(np.array(sorted(self._link_index[n] for n in between), dtype=int))
        self._pair_joints = tuple(joints)
        return tuple(pairs)

    # -- robot states (the mirror writes them) ---------------------------------------------------

    @property
    def robot_ids(self) -> tuple[str, ...]:
        return tuple(self._states)

    def state(self, robot_id: str) -> RobotState:
        """The current state of ``robot_id``."""
        try:
            return self._states[robot_id]
        except KeyError:
            raise KeyError(
                f"unknown robot {robot_id!r}; robots are {', '.join(self._states) or 'none'}"
            ) from None

    def states(self) -> Mapping[str, RobotState]:
        return MappingProxyType(dict(self._states))

    def set_state(self, state: RobotState) -> None:
        """Replaces the state of ``state.robot_id`` (adds the robot when it is new)."""
        with self.lock:
            self._states[state.robot_id] = state
            if self._scene is not None:
                self._place_scene_robot(state)

    def others(self, robot_id: str) -> dict[str, tuple[float, float, float]]:
        """Poses of every robot except ``robot_id``."""
        return {rid: s.pose for rid, s in self._states.items() if rid != robot_id}

    def gaze_joints(self, state: RobotState, iterations: int = 4) -> dict[str, float]:
        """HeadYaw/HeadPitch that centre the user's face in ``state``'s top camera, clipped to the limits.

        Solved by a few fixed-point steps on the real kinematics, since the camera sits in front of and
        above the head's axes and the torso may lean.
        """
        if self.user is None:
            return {}
        from twin.trajectory import to_vector

        ux, uy, _ = self.user.pose
        x, y, th = state.pose
        target_w = np.array([ux, uy, self.user.face_height_m, 1.0])
        t_wg = pose_matrix((x, y, 0.0), (0.0, 0.0, th))
        q = to_vector(state.joints)
        yi, pi = NAO_JOINTS.index("HeadYaw"), NAO_JOINTS.index("HeadPitch")
        ylo, yhi = self.limits.joint_range["HeadYaw"]
        with self.lock:
            t_gb = self.base_in_ground(q, self._support_of(state))
            for _ in range(iterations):
                cam = (
                    t_wg
                    @ t_gb
                    @ self._probe_link_frame(q, "Head")
                    @ pose_matrix(*self.description.camera_top)
                )
                rel = np.linalg.inv(cam) @ target_w
                # NAO's HeadPitch is positive looking down
                q[yi] = min(max(q[yi] + math.atan2(rel[1], rel[0]), ylo), yhi)
                plo, phi = self.limits.head_pitch_range(float(q[yi]))
                q[pi] = min(
                    max(q[pi] - math.atan2(rel[2], math.hypot(rel[0], rel[1])), plo + 1e-3), phi - 1e-3
                )
        return {"HeadYaw": float(q[yi]), "HeadPitch": float(q[pi])}

    def _support_of(self, state: RobotState) -> str:
        posture = self.behaviours.postures.get(state.posture or "")
        return posture.support if posture is not None else "feet"

    # -- kinematics on the probe -----------------------------------------------------------------

    def probe(self, qs: np.ndarray, check_pairs: bool = True) -> ProbeResult:
        """Kinematics of each row of ``qs`` (joint vectors in :data:`NAO_JOINTS` order), in the torso
        frame."""
        pb, c, body = self._pb, self._client, self._probe
        if self._closed:
            raise RuntimeError("this World is closed")
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        n = len(qs)
        com = np.empty((n, 3))
        soles = np.empty((n, 2, 4, 4))
        min_d = np.full(n, np.inf)
        pairs: list[tuple[str, str] | None] = [None] * n
        indices = list(range(len(NAO_JOINTS)))
        l_ankle, r_ankle = self._link_index["l_ankle"], self._link_index["r_ankle"]
        sole_offset = np.array(self.description.sole)
        margin = self.limits.self_collision_margin_m
        base_com = np.array(_PROBE_BASE) - self._probe_origin
        moving = np.ptp(qs, axis=0) > 1e-12 if n > 1 else np.zeros(len(NAO_JOINTS), dtype=bool)
        moving_pairs = [p for p, js in zip(self._pairs, self._pair_joints, strict=True) if moving[js].any()]
        with self.lock:
            for k in range(n):
                pb.resetJointStatesMultiDof(body, indices, [[v] for v in qs[k]], physicsClientId=c)
                links = pb.getLinkStates(body, indices, computeForwardKinematics=1, physicsClientId=c)
                link_com = np.array([s[0] for s in links]) - self._probe_origin
                com[k] = (self._masses[0] * base_com + self._masses[1:] @ link_com) / self._masses.sum()
                for side, idx in enumerate((l_ankle, r_ankle)):
                    rot = quat_to_matrix(links[idx][5])
                    t = np.eye(4)
                    t[:3, :3] = rot
                    t[:3, 3] = np.array(links[idx][4]) - self._probe_origin + rot @ sole_offset
                    soles[k, side] = t
                if check_pairs:
                    # a pair whose joints hold still keeps its distance: check it at the first sample only
                    todo = self._pairs if k == 0 else moving_pairs
                    for ia, ib, na, nb in todo:
                        hits = pb.getClosestPoints(body, body, margin, ia, ib, physicsClientId=c)
                        for h in hits:
                            if h[8] < min_d[k]:
                                min_d[k] = h[8]
                                pairs[k] = (na, nb)
        return ProbeResult(com, soles, min_d, tuple(pairs))

    def closest_distances(self, q: np.ndarray, max_distance_m: float = 0.05) -> dict[tuple[str, str], float]:
        """Closest distance of every non-adjacent link pair within ``max_distance_m`` (for tuning and
        tests)."""
        pb, c, body = self._pb, self._client, self._probe
        out: dict[tuple[str, str], float] = {}
        with self.lock:
            pb.resetJointStatesMultiDof(
                body, list(range(len(NAO_JOINTS))), [[v] for v in q], physicsClientId=c
            )
            for ia, ib, na, nb in self._pairs:
                hits = pb.getClosestPoints(body, body, max_distance_m, ia, ib, physicsClientId=c)
                if hits:
                    out[(na, nb)] = min(h[8] for h in hits)
        return out

    def base_in_ground(self, q: np.ndarray, support: str) -> np.ndarray:
        """4x4 transform of the torso frame in the robot's ground frame (feet on the floor, or seated)."""
        result = self.probe(q[None, :], check_pairs=False)
        return base_in_ground(result.soles[0], support)

    def _probe_link_frame(self, q: np.ndarray, link: str) -> np.ndarray:
        pb, c = self._pb, self._client
        pb.resetJointStatesMultiDof(
            self._probe, list(range(len(NAO_JOINTS))), [[v] for v in q], physicsClientId=c
        )
        s = pb.getLinkState(
            self._probe, self._link_index[link], computeForwardKinematics=1, physicsClientId=c
        )
        t = np.eye(4)
        t[:3, :3] = quat_to_matrix(s[5])
        t[:3, 3] = np.array(s[4]) - self._probe_origin
        return t

    # -- the visible scene -----------------------------------------------------------------------

    def ensure_scene(self) -> None:
        """Builds the floor, walls, robots and user bodies (once)."""
        with self.lock:
            if self._scene is not None:
                return
            self._scene = {}
            build_room(self._pb, self._client, self.room_m)
            for state in self._states.values():
                self._place_scene_robot(state)
            if self.user is not None:
                self._scene.update(build_user(self._pb, self._client, self.user.pose,
                                              self.user.face_height_m, self.user.look_down_rad))

    def _place_scene_robot(self, state: RobotState) -> None:
        from twin.trajectory import to_vector

        pb, c = self._pb, self._client
        assert self._scene is not None
        key = f"robot:{state.robot_id}"
        if key not in self._scene:
            body = self._load_nao((0.0, 0.0, 0.3))
            self._scene[key] = body
            accent = trim_rgba(len([k for k in self._scene if k.startswith("robot:")]) - 1)
            for link in ("torso", "Head", "l_ankle", "r_ankle"):
                pb.changeVisualShape(
                    body,
                    self._link_index[link],
                    rgbaColor=accent if link != "Head" else [0.92, 0.92, 0.9, 1],
                    physicsClientId=c,
                )
        body = self._scene[key]
        q = to_vector(state.joints)
        support = "feet"
        if state.posture in self.behaviours.postures:
            support = self.behaviours.postures[state.posture].support  # type: ignore[index]  # `in` above
        t_gb = self.base_in_ground(q, support)
        x, y, th = state.pose
        t_wg = pose_matrix((x, y, 0.0), (0.0, 0.0, th))
        t_wb = t_wg @ t_gb
        base_inertial = np.array(pb.getDynamicsInfo(body, -1, physicsClientId=c)[3])
        com_pos = t_wb[:3, 3] + t_wb[:3, :3] @ base_inertial
        pb.resetBasePositionAndOrientation(
            body, com_pos.tolist(), matrix_to_quat(t_wb[:3, :3]), physicsClientId=c
        )
        pb.resetJointStatesMultiDof(body, list(range(len(NAO_JOINTS))), [[v] for v in q], physicsClientId=c)

    def head_camera_pose(self, robot_id: str) -> np.ndarray:
        """4x4 world transform of ``robot_id``'s top camera (x forward, z up)."""
        pb, c = self._pb, self._client
        self.ensure_scene()
        assert self._scene is not None
        self._place_scene_robot(self.state(robot_id))
        body = self._scene[f"robot:{robot_id}"]
        s = pb.getLinkState(body, self._link_index["Head"], computeForwardKinematics=1, physicsClientId=c)
        head = np.eye(4)
        head[:3, :3] = quat_to_matrix(s[5])
        head[:3, 3] = s[4]
        return head @ pose_matrix(*self.description.camera_top)

    def head_camera(self, robot_id: str, width: int = 320, height: int = 240) -> np.ndarray:
        """What ``robot_id``'s top head camera sees: (height, width, 3) uint8 RGB, rendered by
        TinyRenderer."""
        from twin.render import render_view

        with self.lock:
            cam = self.head_camera_pose(robot_id)
            eye = cam[:3, 3]
            target = eye + cam[:3, 0]
            return render_view(
                self, eye, target, cam[:3, 2], width, height, fov_deg=CAMERA_VFOV_DEG, near=0.03
            )

    def scene_image(self, width: int = 640, height: int = 480, view: str = "overview") -> np.ndarray:
        """A still of the whole scene, (height, width, 3) uint8 RGB."""
        from twin.render import render_scene

        with self.lock:
            self.ensure_scene()
            return render_scene(self, width, height, view)


class TwinSettings(Protocol):
    """The twin's plain settings (the ``[twin]`` section of a config has them), read only."""

    @property
    def room_m(self) -> tuple[float, float]: ...
    @property
    def user_pose(self) -> tuple[float, float, float]: ...
    @property
    def user_face_height_m(self) -> float: ...
    @property
    def initial_posture(self) -> str: ...
    @property
    def gaze_at_user(self) -> bool: ...


def world_from_settings(
    settings: TwinSettings, robots: Mapping[str, tuple[float, float, float]], **options: Any
) -> World:
    """The World for ``settings`` with each robot at its (x_m, y_m, theta_rad) pose; ``options`` override.

    Example:
        >>> world = world_from_settings(cfg.twin, {a.robot_id: a.pose for a in cfg.agents})  # doctest: +SKIP
    """
    kwargs: dict[str, Any] = {"initial_posture": settings.initial_posture,
                              "gaze_at_user": settings.gaze_at_user}
    kwargs.update(options)
    return World(
        room_m=tuple(settings.room_m),  # type: ignore[arg-type]
        robots={rid: tuple(pose) for rid, pose in robots.items()},  # type: ignore[misc]
        user=UserSpec(tuple(settings.user_pose), settings.user_face_height_m),  # type: ignore[arg-type]
        **kwargs,
    )


__all__ = ["World", "UserSpec", "ProbeResult", "TwinSettings", "world_from_settings"]
