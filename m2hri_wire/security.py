"""Socket security for both ends: CurveZMQ with an allow-list, or plain ZMQ for loopback tests only."""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from m2hri_wire import keys

log = logging.getLogger(__name__)

_LOOPBACK_PREFIXES = ("tcp://127.0.0.1:", "tcp://localhost:", "tcp://[::1]:", "ipc://", "inproc://")


class SecurityError(RuntimeError):
    """The bridge would run unsafely (bad keys, insecure on a network address); it refuses to start."""


@dataclass(frozen=True)
class KeySettings:
    """Where each end finds its keys (see :mod:`m2hri_wire.keys` for the folder layout)."""

    keys_dir: str
    client_key: str = "controller"
    server_key: str = "nao_client"
    allow_dir: str = ""
    insecure: bool = False

    @property
    def allow_path(self) -> Path:
        return Path(self.allow_dir) if self.allow_dir else Path(self.keys_dir) / "authorized"

    @classmethod
    def from_config(cls, bridge: Any) -> KeySettings:
        """From a :class:`m2hri_wire.settings.BridgeConfig` (the ``[bridge]`` section)."""
        return cls(bridge.keys_dir, bridge.client_key, bridge.server_key, bridge.allow_dir, bridge.insecure)


_ENDPOINT_RE = re.compile(r"^(tcp://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.*-]+):[0-9]{1,5}|ipc://.+|inproc://.+)$")


def check_endpoint(endpoint: str, what: str = "bridge.endpoint") -> None:
    """Raises :class:`SecurityError` unless ``endpoint`` looks like ``tcp://HOST:PORT`` (or ipc://)."""
    if not isinstance(endpoint, str) or not _ENDPOINT_RE.match(endpoint):
        raise SecurityError(
            f"{what}: {endpoint!r} is not a ZMQ endpoint; use tcp://HOST:PORT, e.g. tcp://192.168.1.20:5757"
        )
    if endpoint.startswith("tcp://") and int(endpoint.rsplit(":", 1)[1]) > 65535:
        raise SecurityError(
            f"{what}: {endpoint!r} has no valid port; ports are 0..65535 (0 picks a free one)"
        )


def is_loopback(endpoint: str) -> bool:
    """Whether ``endpoint`` stays on this machine (127.0.0.1, localhost, ::1, ipc, inproc)."""
    return isinstance(endpoint, str) and endpoint.startswith(_LOOPBACK_PREFIXES)


def check_local_endpoint(endpoint: str, key: str = "bridge.endpoint") -> None:
    """A nao_client started here must listen on loopback, secure or not (raises :class:`SecurityError`)."""
    check_endpoint(endpoint, key)
    if not is_loopback(endpoint):
        raise SecurityError(
            f"{key}: {endpoint!r} is not a loopback address; bridge.spawn_client = true starts nao_client on "
            "this machine, so use tcp://127.0.0.1:PORT (or set bridge.spawn_client = false to reach a lab "
            "nao_client)"
        )


def check_insecure_endpoint(endpoint: str) -> None:
    """Plain ZMQ is allowed on loopback only: anything else raises :class:`SecurityError`."""
    if not is_loopback(endpoint):
        raise SecurityError(
            f"bridge.insecure = true is only allowed on loopback, not on {endpoint!r}; "
            "use CURVE keys (m2hri keys generate) for a network address"
        )


class _AllowList:
    """ZAP credentials callback: accepts exactly the allow-listed public keys."""

    def __init__(self, allowed: set[bytes]) -> None:
        self._allowed = frozenset(allowed)  # Z85 text, as pyzmq passes the client's key
        self.refused = 0

    def callback(self, domain: str, key: bytes) -> bool:
        ok = key in self._allowed
        if not ok:
            self.refused += 1
            log.warning("refused a controller whose public key is not in the allow-list")
        return ok


def secure_server(ctx: Any, socket: Any, settings: KeySettings, endpoint: str) -> Any:
    """Makes ``socket`` a CURVE server that accepts only allow-listed clients.

    Returns the running authenticator (stop it after closing the socket), or None in insecure mode.

    Raises:
        SecurityError: a key is missing or readable by others, the allow-list is empty, or
            insecure mode on a non-loopback endpoint.
    """
    check_endpoint(endpoint, "bridge.bind")
    if settings.insecure:
        check_insecure_endpoint(endpoint)
        log.warning("bridge running WITHOUT encryption or authentication (insecure test mode)")
        return None
    try:
        pair = keys.load_pair(settings.keys_dir, settings.server_key)
        allowed = keys.load_allow_list(settings.allow_path, settings.keys_dir)
    except keys.KeyFileError as exc:
        raise SecurityError(f"nao_client refuses to start: {exc}") from None
    from zmq.auth.thread import ThreadAuthenticator

    auth = ThreadAuthenticator(ctx, log=logging.getLogger("m2hri_wire.zap"))
    auth.start()
    # never configure_curve(domain="*", location=zmq.auth.CURVE_ALLOW_ANY): only listed keys pass
    auth.configure_curve_callback(domain="*", credentials_provider=_AllowList(allowed))
    socket.curve_secretkey = pair.secret
    socket.curve_publickey = pair.public
    socket.curve_server = True
    return auth


def secure_client(socket: Any, settings: KeySettings, endpoint: str) -> None:
    """Makes ``socket`` a CURVE client that talks only to the pinned nao_client public key."""
    check_endpoint(endpoint)
    if settings.insecure:
        check_insecure_endpoint(endpoint)
        return
    try:
        pair = keys.load_pair(settings.keys_dir, settings.client_key)
        server_public = keys.load_pinned_public(keys.public_path(settings.keys_dir, settings.server_key))
    except keys.KeyFileError as exc:
        raise SecurityError(f"the bridge client refuses to start: {exc}") from None
    socket.curve_secretkey = pair.secret
    socket.curve_publickey = pair.public
    socket.curve_serverkey = server_public
