"""The config sections both ends of the bridge read, and the one converter that validates every section.

The controller reads the whole document (:mod:`m2hri_edge.config`); nao_client reads only its robots (each
``[[agents]]`` entry's name, robot_id, address and pose), ``[twin]`` and ``[bridge]``, with
:func:`load_robot_side`. Both build the sections with :func:`build_section` and run the same checks, so a
value either end refuses gets the same error. A bad value raises :class:`ConfigError` naming the file, the
dotted key and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from m2hri_wire.security import SecurityError, check_endpoint, check_local_endpoint, is_loopback


class ConfigError(ValueError):
    """A configuration value is missing or not allowed. The message names file, key and rule."""


def bounds(
    low: float | None = None, high: float | None = None, *, min_len: int | None = None
) -> dict[str, Any]:
    """Field metadata for numeric bounds (inclusive) or a minimum length."""
    return {"low": low, "high": high, "min_len": min_len}


@dataclass(frozen=True)
class TwinConfig:
    """The PyBullet digital twin: the room, the user, and whether actions are validated."""

    enabled: bool = True
    room_m: tuple[float, float] = (6.0, 6.0)
    user_pose: tuple[float, float, float] = (1.2, 0.0, 3.14159)
    render: bool = False
    # height of the centre of the user's face (1.2 m: an adult seated on a chair)
    user_face_height_m: float = field(default=1.2, metadata=bounds(0.3, 2.2))
    # robots start with the head turned to the user's face, as NAO's basic awareness does
    gaze_at_user: bool = True
    initial_posture: str = "StandInit"
    # how long the twin's approval of an action stays valid for nao_client
    approval_ttl_s: float = field(default=30.0, metadata=bounds(0.1, 3600.0))


@dataclass(frozen=True)
class BridgeConfig:
    """The ZMQ link to nao_client (both ends read this section; see docs/DEPLOY-NAO-LAB.md)."""

    # where the controller connects; nao_client binds here too unless ``bind`` is set
    endpoint: str = "tcp://127.0.0.1:5757"
    keys_dir: str = "data/keys"
    # plain, unauthenticated ZMQ: only for loopback tests, refused on any other address
    insecure: bool = False
    # per attempt: how long the controller waits for any reply before resending
    timeout_ms: int = field(default=2000, metadata=bounds(10, 600_000))
    retries: int = field(default=3, metadata=bounds(0, 20))
    heartbeat_ms: int = field(default=500, metadata=bounds(10, 60_000))
    # nao_client stops a robot when the controller whose command moves it sent nothing for this long
    watchdog_ms: int = field(default=1500, metadata=bounds(50, 600_000))
    # twin-only mode: `m2hri run` starts nao_client (twin adapter) on loopback itself
    spawn_client: bool = True
    # robot_id -> endpoint, for one nao_client per robot; robots not listed use ``endpoint``
    endpoints: dict[str, str] = field(
        default_factory=dict, hash=False
    )  # hash=False keeps the config hashable
    bind: str = ""
    # key pair names in keys_dir: the controller's, and nao_client's (whose public key the controller pins)
    client_key: str = field(default="controller", metadata=bounds(min_len=1))
    server_key: str = field(default="nao_client", metadata=bounds(min_len=1))
    # nao_client's allow-list of controller public keys; "" means <keys_dir>/authorized
    allow_dir: str = ""
    # a command not started within this time after it was issued never runs; nao_client enforces its own
    # value (a deadline later than issued_at + this is refused), so set the same on both ends
    command_ttl_ms: int = field(default=5000, metadata=bounds(10, 600_000))
    # the longest one action may take (a long sentence, a walk) before the controller gives up
    max_action_s: float = field(default=60.0, metadata=bounds(0.1, 3600))
    # how far ahead of nao_client's clock a command's issued_at may be (clocks must be synchronized)
    max_clock_skew_ms: int = field(default=2000, metadata=bounds(0, 600_000))
    max_message_bytes: int = field(default=65536, metadata=bounds(1024, 16 * 1024 * 1024))
    reply_cache: int = field(default=4096, metadata=bounds(16, 1_000_000))
    queue_depth: int = field(default=32, metadata=bounds(1, 10_000))
    # what nao_client drives: the real NAOs over NAOqi, the PyBullet twin, or a recording fake
    adapter: Literal["qi", "twin", "recording"] = "twin"
    # robot ids this nao_client serves; empty means every agent in the config
    robots: tuple[str, ...] = ()
    # nao_client's journal of started command ids and its record of used approvals (so a restart never
    # runs a command twice, nor makes a used approval good again)
    state_dir: str = "data/nao_client"
    # qi adapter: use ALAnimatedSpeech (speech with body language) instead of ALTextToSpeech
    animated_speech: bool = False
    naoqi_timeout_s: float = field(default=10.0, metadata=bounds(0.1, 600))
    # twin adapter: fraction of each action's real duration it takes (0 = at once, 1 = real time)
    twin_time_scale: float = field(default=0.0, metadata=bounds(0.0, 10.0))


@dataclass(frozen=True)
class RobotEntry:
    """What nao_client needs of one ``[[agents]]`` entry: which robot, at which NAOqi address and pose."""

    name: str = field(metadata=bounds(min_len=1))
    robot_id: str = field(metadata=bounds(min_len=1))
    address: str = ""
    # pose in the room: x_m, y_m, theta_rad (the twin places the robot there)
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)


ROBOT_KEYS = tuple(f.name for f in dataclasses.fields(RobotEntry))


def replace_sections(cfg: Any, **sections: Any) -> Any:
    """A copy of a config dataclass with whole sections or fields replaced (``bridge={"bind": ...}``)."""
    changes: dict[str, Any] = {}
    for name, value in sections.items():
        current = getattr(cfg, name)
        if isinstance(value, dict) and dataclasses.is_dataclass(current) and not isinstance(current, type):
            value = dataclasses.replace(current, **value)
        changes[name] = value
    return dataclasses.replace(cfg, **changes)


@dataclass(frozen=True)
class RobotSideConfig:
    """The part of an app config nao_client reads; the other sections are the controller's.

    An agent's other keys (personality, voice, ...) and the other tables are not read here: the controller
    validates the whole document. An :class:`m2hri_edge.config.AppConfig` has the same attributes.
    """

    agents: tuple[RobotEntry, ...] = field(metadata=bounds(min_len=1))
    twin: TwinConfig = field(default_factory=TwinConfig)
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    # where the file was read from (not a TOML key)
    source: str = field(default="<memory>", metadata={"internal": True})

    def with_overrides(self, **sections: Any) -> RobotSideConfig:
        """A copy with whole sections or fields replaced, e.g. ``with_overrides(bridge={"bind": ...})``."""
        return typing.cast(RobotSideConfig, replace_sections(self, **sections))


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if dataclasses.is_dataclass(tp):
        return "a table"
    if origin in (tuple, list):
        return "an array"
    return getattr(tp, "__name__", str(tp))


def _convert(tp: Any, value: Any, where: str, meta: dict[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(options[0], value, where, meta)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(
                f"{where}: {value!r} is not allowed; use one of {', '.join(map(repr, choices))}"
            )
        return value
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        return build_section(tp, value, where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected an array, got {type(value).__name__} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            items = tuple(_convert(args[0], v, f"{where}[{i}]", {}) for i, v in enumerate(value))
        else:
            if len(value) != len(args):
                raise ConfigError(f"{where}: expected an array of {len(args)} values, got {len(value)}")
            items = tuple(
                _convert(a, v, f"{where}[{i}]", {}) for i, (a, v) in enumerate(zip(args, value, strict=True))
            )
        if meta.get("min_len") is not None and len(items) < meta["min_len"]:
            raise ConfigError(f"{where}: needs at least {meta['min_len']} entries")
        return items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table")
        _, vt = typing.get_args(tp)
        return {str(k): _convert(vt, v, f"{where}.{k}", {}) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        # a bool is an int in Python; in a config it is a mistake
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {type(value).__name__} {value!r}")
        _check_range(value, where, meta)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        _check_range(float(value), where, meta)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {type(value).__name__} {value!r}")
        if meta.get("min_len") and len(value.strip()) < meta["min_len"]:
            raise ConfigError(f"{where}: must not be empty")
        return value
    raise ConfigError(f"{where}: unsupported type {tp!r}")  # pragma: no cover - programming error


def _check_range(value: float, where: str, meta: dict[str, Any]) -> None:
    low, high = meta.get("low"), meta.get("high")
    if (low is not None and value < low) or (high is not None and value > high):
        raise ConfigError(f"{where}: {value!r} is out of range; allowed {low}..{high}")


def build_section(cls: type, data: dict[str, Any], where: str) -> Any:
    """Converts ``data`` into the config dataclass ``cls``; errors name ``where`` and the key."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r}; allowed keys are {', '.join(sorted(fields))}"
        )
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{where}.{name}" if where else name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{key}: missing; expected {_type_name(hints[name])}")
            continue
        kwargs[name] = _convert(hints[name], data[name], key, dict(f.metadata))
    return cls(**kwargs)


def check_robot_ids(robot_ids: Sequence[str]) -> str | None:
    """Each robot is served once: its id must be unique."""
    if len(set(robot_ids)) != len(robot_ids):
        return f"agents: robot_id values must be unique, got {list(robot_ids)}"
    return None


def check_room(twin: TwinConfig, agent_poses: Sequence[tuple[float, float, float]]) -> str | None:
    """Every pose inside the room (centred on 0, 0), so the twin never starts with a robot in a wall."""
    w, d = twin.room_m
    if w <= 0 or d <= 0:
        return f"twin.room_m: {[w, d]} must be two sizes above 0 (width, depth in metres)"
    poses = [(f"agents[{i}].pose", p) for i, p in enumerate(agent_poses)]
    poses.append(("twin.user_pose", twin.user_pose))
    for key, (x, y, _) in poses:
        if abs(x) > w / 2 or abs(y) > d / 2:
            return f"{key}: ({x:g}, {y:g}) is outside the {w:g} x {d:g} m room (twin.room_m, centred on 0, 0)"
    return None


def check_bridge(b: BridgeConfig, spawns_client: bool = False) -> str | None:
    """Endpoints well formed; loopback where nao_client is started here (``spawns_client``) or the link is
    plain."""
    named = [("bridge.endpoint", b.endpoint)] + ([("bridge.bind", b.bind)] if b.bind else [])
    named += [(f"bridge.endpoints.{robot}", e) for robot, e in b.endpoints.items()]
    try:
        for key, endpoint in named:
            check_endpoint(endpoint, key)
        if spawns_client:
            check_local_endpoint(*((b.bind, "bridge.bind") if b.bind else (b.endpoint, "bridge.endpoint")))
    except SecurityError as exc:
        return str(exc)
    for key, endpoint in named:
        if b.insecure and not is_loopback(endpoint):
            return f"{key}: bridge.insecure = true is only allowed on loopback, not on {endpoint!r}"
    return None


def read_toml(
    path: str | Path, overrides: Mapping[str, Mapping[str, Any]] | None = None
) -> tuple[dict[str, Any], str]:
    """A config file's document (``overrides``, section -> {key: value}, merged in) and its source name."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    for section, values in (overrides or {}).items():
        if not isinstance(data.get(section, {}), dict) or not isinstance(values, dict):
            raise ConfigError(f"{path}: override of {section!r} must be a table")
        data[section] = {**data.get(section, {}), **values}
    return data, str(path) + (" (with overrides)" if overrides else "")


def robot_side_from_dict(data: Mapping[str, Any], source: str = "<memory>") -> RobotSideConfig:
    """Validates the robot side of a parsed config document. Errors start with ``source``."""
    doc: dict[str, Any] = {k: data[k] for k in ("agents", "twin", "bridge") if k in data}
    if isinstance(doc.get("agents"), list):
        doc["agents"] = [
            {k: v for k, v in a.items() if k in ROBOT_KEYS} if isinstance(a, dict) else a
            for a in doc["agents"]
        ]
    try:
        cfg = build_section(RobotSideConfig, doc, "")
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    problem = (
        check_robot_ids([a.robot_id for a in cfg.agents])
        or check_room(cfg.twin, [a.pose for a in cfg.agents])
        or check_bridge(cfg.bridge)
    )
    if problem:
        raise ConfigError(f"{source}: {problem}")
    return dataclasses.replace(cfg, source=source)


def load_robot_side(path: str | Path) -> RobotSideConfig:
    """Reads and validates the robot side of a TOML config file (what nao_client serves)."""
    return robot_side_from_dict(*read_toml(path))
