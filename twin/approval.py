"""Approvals: proof that the twin validated exactly this action for exactly this robot, recently.

An approval is an HMAC-SHA256, under a key shared by the twin gate and nao_client, over the robot id, a
SHA-256 of the action's canonical JSON, an id and an expiry time. nao_client verifies it before anything
moves, so an action that was changed, replayed to another robot, or never validated is refused.

Example:
    >>> key = b"k" * 32
    >>> a = approve("nao-a", {"name": "gesture", "params": {"name": "wave"}}, key=key, ttl_s=5.0, now=100.0)
    >>> verify(a, "nao-a", {"name": "gesture", "params": {"name": "wave"}}, key=key, now=101.0)
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import time
import uuid
from collections.abc import Mapping
from typing import Any

_FIELDS = ("id", "robot", "action_sha256", "expires_at", "mac")
_MIN_KEY_BYTES = 16


class ApprovalError(ValueError):
    """An approval is missing, malformed, expired, for another robot, or does not match the action.

    Attributes:
        reason: one of "missing", "malformed", "bad_key", "expired", "wrong_robot", "action_changed",
            "bad_mac".
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def canonical_json(obj: Any) -> str:
    """The one JSON spelling both sides hash: sorted keys, no spaces, UTF-8 characters kept."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def action_sha256(action: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of an action's canonical JSON."""
    try:
        text = canonical_json({"name": action["name"], "params": dict(action.get("params") or {})})
    except (KeyError, TypeError, ValueError) as exc:
        raise ApprovalError("malformed", f"the action cannot be hashed: {exc}") from None
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _mac(key: bytes, body: Mapping[str, Any]) -> str:
    return hmac.new(key, canonical_json(body).encode("utf-8"), hashlib.sha256).hexdigest()


def _check_key(key: bytes) -> None:
    if not isinstance(key, (bytes, bytearray)) or len(key) < _MIN_KEY_BYTES:
        raise ApprovalError("bad_key", f"the approval key must be at least {_MIN_KEY_BYTES} bytes")


def approve(
    robot_id: str, action: Mapping[str, Any], *, key: bytes, ttl_s: float, now: float | None = None
) -> dict[str, Any]:
    """An approval for ``action`` on ``robot_id`` that expires ``ttl_s`` seconds from ``now``.

    Returns:
        {"id", "robot", "action_sha256", "expires_at", "mac"}, JSON-ready.
    """
    _check_key(key)
    if (
        isinstance(ttl_s, bool)
        or not isinstance(ttl_s, (int, float))
        or not math.isfinite(ttl_s)
        or ttl_s <= 0
    ):
        raise ValueError(f"ttl_s must be a positive number of seconds, got {ttl_s!r}")
    now = time.time() if now is None else now
    body = {
        "id": uuid.uuid4().hex,
        "robot": str(robot_id),
        "action_sha256": action_sha256(action),
        "expires_at": float(now) + float(ttl_s),
    }
    return {**body, "mac": _mac(bytes(key), body)}


def verify(
    approval: Mapping[str, Any] | None,
    robot_id: str,
    action: Mapping[str, Any],
    *,
    key: bytes,
    now: float | None = None,
) -> None:
    """Checks that ``approval`` covers ``action`` on ``robot_id`` now.

    Raises:
        ApprovalError: with ``reason`` missing, malformed, bad_key, bad_mac, wrong_robot, action_changed or
            expired.
    """
    _check_key(key)
    if approval is None:
        raise ApprovalError("missing", "the action carries no approval from the twin")
    if not isinstance(approval, Mapping) or any(f not in approval for f in _FIELDS):
        raise ApprovalError("malformed", f"an approval needs the fields {', '.join(_FIELDS)}")
    body = {f: approval[f] for f in _FIELDS if f != "mac"}
    if not isinstance(approval["mac"], str) or not isinstance(body["expires_at"], (int, float)):
        raise ApprovalError("malformed", "mac must be a string and expires_at a number")
    try:
        expected = _mac(bytes(key), body)
    except (TypeError, ValueError) as exc:
        raise ApprovalError("malformed", str(exc)) from None
    # the MAC first: nothing else in an unauthenticated approval is worth trusting
    if not hmac.compare_digest(expected, approval["mac"]):
        raise ApprovalError("bad_mac", "the approval was not issued with this key or was altered")
    if body["robot"] != robot_id:
        raise ApprovalError("wrong_robot", f"the approval is for robot {body['robot']!r}, not {robot_id!r}")
    if not hmac.compare_digest(str(body["action_sha256"]), action_sha256(action)):
        raise ApprovalError("action_changed", "the action differs from the one the twin validated")
    now = time.time() if now is None else now
    if now > float(body["expires_at"]):
        raise ApprovalError("expired", f"the approval expired {now - float(body['expires_at']):.1f} s ago")
