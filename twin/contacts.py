"""Where a NAO touches the floor: pure geometry of its soles and seat, in the torso frame.

The World (to place a robot on the floor) and the validator (for the support polygon) both need it; it reads
nothing but its arguments.
"""

from __future__ import annotations

import math

import numpy as np

from twin.model import sole_corners

# the seat of a sitting NAO: bottom of the pelvis box in the torso frame (see model._SHAPES["torso"])
_SEAT_CORNERS = tuple((x, y, -0.086) for x in (-0.052, 0.032) for y in (-0.072, 0.072))
# a point this close to the floor carries weight
SEAT_CONTACT_M = 0.01


def seat_corners() -> np.ndarray:
    """The four corners of the seat, (4, 3) in the torso frame."""
    return np.array(_SEAT_CORNERS)


def ground_frame(soles: np.ndarray) -> np.ndarray:
    """The ground frame in the torso frame for feet support: midway between the soles, left sole's axes."""
    g = soles[0].copy()
    g[:3, 3] = (soles[0][:3, 3] + soles[1][:3, 3]) / 2
    return g


def rigid_inverse(t: np.ndarray) -> np.ndarray:
    """The inverse of a 4x4 rigid transform."""
    inv = np.eye(4)
    inv[:3, :3] = t[:3, :3].T
    inv[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return inv


def seated_contacts(soles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Candidate floor contacts of a sitting robot in the torso frame: (seat corners, sole corners)."""
    corners = np.hstack([sole_corners(), np.ones((4, 1))])
    feet = np.vstack([(soles[s] @ corners.T).T[:, :3] for s in (0, 1)])
    return seat_corners(), feet


def _pitch(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def base_in_ground(soles: np.ndarray, support: str) -> np.ndarray:
    """Transform of the torso frame in the ground frame (z up, origin on the floor).

    Standing, the ground is the plane of the soles. Sitting (or sitting down), the robot stands on its feet
    while its seat is above the floor; once the seat would go through the floor, the torso pitches (found by
    bisection) until its seat and its lowest foot point both touch the floor.
    """
    standing = rigid_inverse(ground_frame(soles))
    if support == "feet":
        return standing
    seat, feet = seated_contacts(soles)

    def gap(phi: float) -> float:
        r = _pitch(phi)
        return float(np.min((seat @ r.T)[:, 2]) - np.min((feet @ r.T)[:, 2]))

    lo, hi = -1.2, 1.2
    phi = 0.0
    if gap(lo) * gap(hi) < 0:
        for _ in range(30):
            mid = (lo + hi) / 2
            if gap(lo) * gap(mid) <= 0:
                hi = mid
            else:
                lo = mid
        phi = (lo + hi) / 2
    r = _pitch(phi)
    t = np.eye(4)
    t[:3, :3] = r
    t[2, 3] = -float(np.min(np.vstack([seat, feet]) @ r.T, axis=0)[2])
    return t
