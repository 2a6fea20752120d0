"""The bridge wire protocol, shared by the controller (DEALER) and nao_client (ROUTER).

Every message is one ZMQ frame of UTF-8 JSON (an object), optionally followed by one binary frame
for camera images. Each object carries the protocol version ``v``, a ``type`` and an ``id``; the
schema for each type is below. :func:`decode` is the only way bytes from the network become a
:class:`Message`: it checks the size limit, the encoding, the JSON, the schema and the version,
and raises :class:`ProtocolError` with a reason code for anything else, never another exception.

Controller -> nao_client: ``command`` (approved actions for one robot, with a deadline),
``stop`` (halt motion now), ``heartbeat``, ``frame_request``.
nao_client -> controller: ``ack``, ``progress``, ``done``, ``rejected`` (with a reason code),
``error``, ``heartbeat``, ``stopped``, ``frame`` (+ image frame), ``event`` (fall, battery, touch,
emergency stop).

This module imports only the standard library and jsonschema, so nao_client can use it without
the controller's package.
"""

from __future__ import annotations

import json
import math
import re
import time
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import jsonschema

PROTOCOL_VERSION = 1
# commands are small (a few actions with short params); a camera frame travels as a separate blob
MAX_MESSAGE_BYTES = 64 * 1024
MAX_FRAME_BYTES = 4 * 1024 * 1024
MAX_STEPS = 16
# nao_client prints this line (then its bound endpoint) on stdout once it serves; a parent waits for it
READY_PREFIX = "NAO_CLIENT_READY "

REQUEST_TYPES = ("command", "stop", "heartbeat", "frame_request")
REPLY_TYPES = ("ack", "progress", "done", "rejected", "error", "heartbeat", "stopped", "frame", "event")
FINAL_TYPES = ("done", "rejected", "error")
EVENT_KINDS = ("fall", "battery", "touch", "emergency_stop")

# reason codes in "rejected" and "error" replies
REASONS = (
    "expired",  # the command's deadline passed before it could start
    "clock_skew",  # issued_at lies too far in the future for the server's clock
    "ttl_exceeded",  # the deadline lies further after issued_at than nao_client's command_ttl_ms
    "approval_missing",
    "approval_invalid",  # bad MAC, for another robot, action changed, or approval expired
    "validation_failed",  # nao_client's own run of the twin validator refused the action
    "unknown_robot",
    "busy",  # the robot's command queue is full
    "stopped",  # an emergency stop or the watchdog cancelled it
    "interrupted",  # nao_client restarted while running it; it is not run a second time
    "adapter_failed",  # the robot (or twin) reported an error while executing
    "bad_message",
    "unsupported_version",
)

_ID = {"type": "string", "pattern": "^[A-Za-z0-9_.:-]{1,64}$"}
_NAME = {"type": "string", "minLength": 1, "maxLength": 64}
_TIME = {"type": "number"}
_ACTION = {
    "type": "object",
    "required": ["name", "params"],
    "additionalProperties": False,
    "properties": {
        "name": {"type": "string", "pattern": "^[a-z_]{1,32}$"},
        "params": {"type": "object", "maxProperties": 16},
    },
}
_APPROVAL = {"type": "object", "maxProperties": 16}
_BASE = {"v": {"type": "integer"}, "type": {"type": "string"}, "id": _ID, "sent_at": _TIME}


def _schema(required: Sequence[str], **props: Any) -> dict[str, Any]:
    return {
        "type": "object",
        "required": ["v", "type", "id", *required],
        "additionalProperties": False,
        "properties": {**_BASE, **props},
    }


SCHEMAS: dict[str, dict[str, Any]] = {
    "command": _schema(
        ["robot", "issued_at", "deadline", "steps"],
        robot=_NAME,
        issued_at=_TIME,
        deadline=_TIME,
        steps={
            "type": "array",
            "minItems": 1,
            "maxItems": MAX_STEPS,
            "items": {
                "type": "object",
                "required": ["action"],
                "additionalProperties": False,
                "properties": {"action": _ACTION, "approval": {"anyOf": [_APPROVAL, {"type": "null"}]}},
            },
        },
    ),
    "stop": _schema(["robot"], robot=_NAME, reason={"type": "string", "maxLength": 200}),
    "heartbeat": _schema([], server_time=_TIME),
    "frame_request": _schema(["robot"], robot=_NAME, camera={"enum": ["top", "bottom"]}),
    "ack": _schema(["robot"], robot=_NAME, duplicate={"type": "boolean"}, queued={"type": "integer"}),
    "progress": _schema(
        ["step", "ok"],
        step={"type": "integer", "minimum": 0},
        ok={"type": "boolean"},
        detail={"type": "string"},
        duration_s=_TIME,
    ),
    "done": _schema(
        ["ok", "results"],
        ok={"type": "boolean"},
        results={
            "type": "array",
            "items": {
                "type": "object",
                "required": ["ok"],
                "properties": {"ok": {"type": "boolean"}, "detail": {"type": "string"}, "duration_s": _TIME},
            },
        },
        duration_s=_TIME,
        detail={"type": "string"},
    ),
    "rejected": _schema(
        ["reason"],
        reason={"enum": list(REASONS)},
        detail={"type": "string"},
        reasons={"type": "array", "items": {"type": "string"}},
        step={"type": "integer"},
    ),
    "error": _schema(["reason"], reason={"enum": list(REASONS)}, detail={"type": "string"}),
    "stopped": _schema(["robots"], robots={"type": "array", "items": _NAME}),
    "frame": _schema(
        ["robot", "width", "height", "encoding"],
        robot=_NAME,
        camera={"enum": ["top", "bottom"]},
        width={"type": "integer", "minimum": 1, "maximum": 4096},
        height={"type": "integer", "minimum": 1, "maximum": 4096},
        encoding={"enum": ["rgb8"]},
        ok={"type": "boolean"},
        detail={"type": "string"},
    ),
    "event": _schema(
        ["robot", "event"], robot=_NAME, event={"enum": list(EVENT_KINDS)}, data={"type": "object"}
    ),
}
_VALIDATORS = {name: jsonschema.Draft202012Validator(s) for name, s in SCHEMAS.items()}
_TYPE_RE = re.compile(r"^[a-z_]{1,20}$")


class ProtocolError(ValueError):
    """Bytes that are not a valid bridge message. ``reason`` is a code from :data:`REASONS`."""

    def __init__(self, reason: str, detail: str, msg_id: str | None = None) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail
        # the id of the offending message when it could be read, so the sender can be told
        self.msg_id = msg_id


@dataclass(frozen=True)
class Message:
    """One decoded bridge message: its JSON body and, for ``frame``, the image bytes."""

    body: Mapping[str, Any]
    blob: bytes | None = None

    @property
    def type(self) -> str:
        return str(self.body["type"])

    @property
    def id(self) -> str:
        return str(self.body["id"])

    def get(self, key: str, default: Any = None) -> Any:
        return self.body.get(key, default)


def new_command_id() -> str:
    """A random command id; a retry reuses the id so nao_client can run the command once."""
    return uuid.uuid4().hex


def canonical_json(obj: Any) -> str:
    """The canonical JSON the twin's approval MAC covers (sorted keys, no spaces)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def message(kind: str, msg_id: str | None = None, **fields: Any) -> dict[str, Any]:
    """A message body of type ``kind`` with version, id and send time filled in."""
    body: dict[str, Any] = {"v": PROTOCOL_VERSION, "type": kind, "id": msg_id or new_command_id()}
    body["sent_at"] = time.time()
    body.update({k: v for k, v in fields.items() if v is not None})
    return body


def command(
    robot: str,
    steps: Sequence[tuple[Mapping[str, Any], Mapping[str, Any] | None]],
    *,
    ttl_s: float,
    msg_id: str | None = None,
    now: float | None = None,
) -> dict[str, Any]:
    """A ``command`` body: ``steps`` are (action dict, approval dict or None) pairs, run in order."""
    issued = time.time() if now is None else now
    return message(
        "command",
        msg_id,
        robot=robot,
        issued_at=issued,
        deadline=issued + ttl_s,
        steps=[
            {"action": {"name": a["name"], "params": dict(a["params"])}, "approval": ap} for a, ap in steps
        ],
    )


def encode(body: Mapping[str, Any], blob: bytes | None = None, *, check: bool = False) -> list[bytes]:
    """The ZMQ frames for ``body``.

    The receiver always validates; ``check=True`` validates here too (tests do, to catch a sender's
    bug at its source; on the hot path it would double the schema cost of every message).
    """
    if check:
        _validate(body)
    raw = canonical_json(body).encode("utf-8")
    frames = [raw]
    if blob is not None:
        frames.append(bytes(blob))
    return frames


def decode(
    frames: Sequence[bytes],
    *,
    max_bytes: int = MAX_MESSAGE_BYTES,
    max_blob_bytes: int = 0,
    allowed: Sequence[str] | None = None,
) -> Message:
    """Parses untrusted ZMQ frames into a :class:`Message` or raises :class:`ProtocolError`.

    Args:
        frames: the message parts as received (without any ROUTER identity frame).
        max_bytes: the largest JSON part accepted.
        max_blob_bytes: the largest binary part accepted; 0 means no binary part is allowed.
        allowed: message types the receiver accepts (e.g. :data:`REQUEST_TYPES` on the server).
    """
    if not frames:
        raise ProtocolError("bad_message", "empty message")
    if len(frames) > 2:
        raise ProtocolError("bad_message", f"{len(frames)} frames; at most 2 are allowed")
    raw = frames[0]
    if len(raw) > max_bytes:
        raise ProtocolError("bad_message", f"message of {len(raw)} bytes exceeds the limit of {max_bytes}")
    try:
        text = bytes(raw).decode("utf-8")
        body = json.loads(text, parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ProtocolError("bad_message", f"not UTF-8 JSON: {str(exc)[:120]}") from None
    if not isinstance(body, dict):
        raise ProtocolError("bad_message", f"expected a JSON object, got {type(body).__name__}")
    msg_id = body.get("id") if isinstance(body.get("id"), str) and len(body["id"]) <= 64 else None
    if body.get("v") != PROTOCOL_VERSION:
        raise ProtocolError(
            "unsupported_version",
            f"protocol version {body.get('v')!r}; this end speaks {PROTOCOL_VERSION}",
            msg_id,
        )
    kind = body.get("type")
    if not isinstance(kind, str) or not _TYPE_RE.match(kind) or kind not in SCHEMAS:
        raise ProtocolError("bad_message", f"unknown message type {str(kind)[:30]!r}", msg_id)
    if allowed is not None and kind not in allowed:
        raise ProtocolError("bad_message", f"message type {kind!r} is not accepted here", msg_id)
    try:
        _validate(body)
    except ProtocolError as exc:
        exc.msg_id = msg_id
        raise
    blob = None
    if len(frames) == 2:
        if kind != "frame" or max_blob_bytes <= 0:
            raise ProtocolError("bad_message", f"a {kind!r} message has no binary part", msg_id)
        blob = bytes(frames[1])
        if len(blob) > max_blob_bytes:
            raise ProtocolError(
                "bad_message", f"binary part of {len(blob)} bytes exceeds {max_blob_bytes}", msg_id
            )
    return Message(body, blob)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def _validate(body: Mapping[str, Any]) -> None:
    kind = body.get("type")
    validator = _VALIDATORS.get(kind) if isinstance(kind, str) else None
    if validator is None:
        raise ProtocolError("bad_message", f"unknown message type {kind!r}")
    # is_valid is the fast path; the (slower) error search only runs for a message being refused
    error = (
        None if validator.is_valid(body) else jsonschema.exceptions.best_match(validator.iter_errors(body))
    )
    if error is not None:
        where = "/".join(str(p) for p in error.absolute_path) or "(message)"
        raise ProtocolError("bad_message", f"{kind} {where}: {error.message[:200]}")
    for key in ("sent_at", "issued_at", "deadline", "server_time"):
        value = body.get(key)
        if value is not None and not math.isfinite(value):
            raise ProtocolError("bad_message", f"{kind} {key}: must be finite")


@dataclass
class ReplyCache:
    """The last replies by command id, bounded, so a retried or duplicated command runs once.

    An entry is created when a command is accepted (state "running", reply = its ack) and
    replaced by its final reply when it finishes. When full, the oldest finished entry goes first.
    The reply is whatever the owner stores (nao_client keeps the encoded frames, to resend as is).
    """

    capacity: int = 4096
    _entries: dict[str, tuple[bool, Any]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, msg_id: str) -> tuple[bool, Any] | None:
        """(finished, reply) for a known id, else None."""
        return self._entries.get(msg_id)

    def put(self, msg_id: str, reply: Any, *, finished: bool) -> None:
        # evict first, so the size never exceeds the capacity, not even between two statements
        if self._entries.pop(msg_id, None) is None and len(self._entries) >= self.capacity:
            self._evict()
        self._entries[msg_id] = (finished, reply)

    def _evict(self) -> None:
        # dicts keep insertion order: the first finished entry is the oldest finished one
        for key, (finished, _) in self._entries.items():
            if finished:
                del self._entries[key]
                return
        # everything is still running (cannot exceed the queue bounds in practice): drop the oldest
        del self._entries[next(iter(self._entries))]
