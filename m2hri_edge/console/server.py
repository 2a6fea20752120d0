"""The console's HTTP server: the page, its event stream, the twin's images and the operator API.

Standard library only (``http.server`` with one thread per request). Security, in order of checks:

1. **Host**: the request's Host header must name the address the console is bound to (on loopback:
   127.0.0.1, localhost or ::1), so a web page that rebinds its own name to 127.0.0.1 is refused.
2. **Token**: beyond loopback every request needs the operator's token (``X-Console-Token`` header, or
   ``?token=`` for the page, its images and the event stream, which cannot set headers). On loopback a
   random token is made at start-up and written into the page.
3. **State changes** (every POST) need the token in the ``X-Console-Token`` header, a JSON body, and an
   ``Origin`` (when the browser sends one) equal to this console's own: a cross-site form or fetch
   cannot set the header without a CORS preflight, which this server never grants.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import logging
import secrets
import struct
import threading
import zlib
from collections.abc import Callable
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np

from m2hri_edge.console.hub import EventHub
from m2hri_edge.console.operator import Operator, OperatorError
from m2hri_edge.execution.base import RobotCamera

log = logging.getLogger(__name__)

TOKEN_HEADER = "X-Console-Token"
MAX_BODY_BYTES = 64 * 1024
MIN_TOKEN_CHARS = 16
KEEPALIVE_S = 10.0


class NotFound(LookupError):
    """No endpoint at this path."""


class ConsoleError(ValueError):
    """The console cannot start as asked (address, token); the message says what to change."""


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and "localhost"; anything else (0.0.0.0 included) is beyond loopback."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_token(host: str, token: str | None) -> str:
    """The token the console will require: the operator's, or a random one on loopback only.

    Raises:
        ConsoleError: beyond loopback without a token, or a token too short to resist guessing.
    """
    if token is not None:
        token = token.strip()
        if len(token) < MIN_TOKEN_CHARS:
            raise ConsoleError(
                f"the console token must have at least {MIN_TOKEN_CHARS} characters, got {len(token)}"
            )
        return token
    if not is_loopback(host):
        raise ConsoleError(
            f"binding the console to {host} (beyond loopback) "
            "needs an operator token: pass --token-file FILE "
            "or set M2HRI_CONSOLE_TOKEN"
        )
    return secrets.token_urlsafe(24)


def encode_png(image: np.ndarray) -> bytes:
    """An RGB uint8 image (H, W, 3) as PNG bytes (zlib from the standard library; no imaging package)."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
    h, w = image.shape[:2]
    rows = np.concatenate([np.zeros((h, 1), np.uint8), np.ascontiguousarray(image).reshape(h, w * 3)], axis=1)

    def chunk(tag: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
        )

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(rows.tobytes(), 6))
        + chunk(b"IEND", b"")
    )


class TwinView:
    """The twin's rendered images: the room from above the user, and each robot's head camera."""

    def __init__(self, session: Any, executor: Any) -> None:
        self.session = session
        self.executor = executor
        self._lock = threading.Lock()  # one render at a time: TinyRenderer runs on the CPU

    def png(self, view: str) -> bytes | None:
        """PNG bytes of ``overview`` or an agent's camera; None when there is no twin."""
        gate = self.session.gate
        if gate is None:
            return None
        with self._lock:
            if view == "overview":
                image = gate.world.scene_image(480, 360)
            elif view in self.session.agents:
                image = self._camera(gate, view)
            else:
                raise OperatorError(
                    f"view: unknown view {view!r}; use overview or one of {', '.join(self.session.agents)}"
                )
        return encode_png(image)

    def _camera(self, gate: Any, agent: str) -> np.ndarray:
        # through the bridge the robot's own camera (nao_client's twin) shows where it really is
        image = self.executor.frame(agent) if isinstance(self.executor, RobotCamera) else None
        return image if image is not None else gate.head_camera(agent)


class ConsoleServer:
    """Serves one :class:`Operator` on ``host:port`` (port 0: a free one, see :attr:`url`).

    Args:
        operator: the controls of the running session.
        hub: the session's event stream.
        host: the address to bind; beyond loopback only with ``token``.
        token: the operator's token; None makes a random one (loopback only).
        study: the study blocks the page may start (:class:`m2hri_edge.console.study.StudyControl`), or None.
    """

    def __init__(
        self,
        operator: Operator,
        hub: EventHub,
        *,
        host: str = "127.0.0.1",
        port: int = 8765,
        token: str | None = None,
        study: Any = None,
    ) -> None:
        self.operator = operator
        self.hub = hub
        self.token = check_token(host, token)
        self.loopback = is_loopback(host)
        self.study = study
        self.twin = TwinView(operator.session, operator.raw_executor)
        self._stopping = threading.Event()
        handler = type("Handler", (_Handler,), {"console": self})
        self.httpd = ThreadingHTTPServer((host, port), handler)
        self.httpd.daemon_threads = True
        self.host = host
        self.port = int(self.httpd.server_address[1])
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        shown = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{shown}:{self.port}/"

    def allowed_hosts(self) -> set[str] | None:
        """Host header values this console answers to; None (any) when bound to every address."""
        if self.host in ("0.0.0.0", "::", ""):
            return None  # every request needs the token there, which a rebinding page does not have
        names = {self.host, f"[{self.host}]"}
        if self.loopback:
            names |= {"127.0.0.1", "localhost", "[::1]"}
        return {f"{n}:{self.port}" for n in names}

    def start(self) -> ConsoleServer:
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="console-http", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stopping.set()
        self.hub.close()
        self.httpd.shutdown()
        self.httpd.server_close()
        if self._thread is not None:
            self._thread.join(5.0)

    # -- the API ------------------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        """What the page needs on load: agents, gestures, memory agents, controls' state."""
        session = self.operator.session
        agents = []
        for a in session.agents.values():
            gestures = (
                a.capabilities.specs["gesture"].params["name"].choices
                if "gesture" in a.capabilities.specs
                else ()
            )
            agents.append({"name": a.name, "robot_id": a.robot_id, "gestures": list(gestures)})
        return {
            "agents": agents,
            "status": self.operator.status(),
            "stop": self.operator.last_stop,
            "memory_agents": self.operator.memory_agents(),
            "twin": session.gate is not None,
            "study": self.study.describe() if self.study is not None else None,
            "user_id": session.user_id,
            "tau": session.coordinator.tau,
        }

    def get(self, path: str, query: dict[str, str]) -> Any:
        op = self.operator
        if path == "/api/state":
            return self.state()
        if path == "/api/memory/users":
            return {"users": op.memory_users(query.get("agent", ""))}
        if path == "/api/memory/records":
            return {"records": op.memory_records(query.get("agent", ""), query.get("user", ""))}
        if path == "/api/memory/search":
            return {
                "hits": op.memory_search(
                    query.get("agent", ""),
                    query.get("user", ""),
                    query.get("q", ""),
                    _int(query.get("k", "10"), "k"),
                )
            }
        if path == "/api/study" and self.study is not None:
            return self.study.describe()
        raise NotFound(path)

    def post(self, path: str, body: dict[str, Any]) -> Any:
        op = self.operator
        if path == "/api/stop":
            return op.emergency_stop()
        if path == "/api/pause":
            op.pause()
            return op.status()
        if path == "/api/resume":
            op.resume()
            return op.status()
        if path == "/api/turn":
            return {"job": op.user_turn(_str(body, "text"), body.get("user_id") or None).id}
        if path == "/api/override":
            op.set_override(body.get("agents"), once=bool(body.get("once", True)))
            return op.status()
        if path == "/api/wizard":
            job = op.wizard(
                _str(body, "agent"), text=str(body.get("text") or ""), gesture=str(body.get("gesture") or "")
            )
            return {"job": job.id}
        if path == "/api/memory/delete":
            return {"removed": op.memory_delete(_str(body, "agent"), _str(body, "kind"), _str(body, "id"))}
        if path == "/api/memory/forget":
            return {"removed": op.forget_participant(_str(body, "user"), str(body.get("confirm", "")))}
        if path == "/api/study/start" and self.study is not None:
            return self.study.start(_str(body, "block"))
        raise NotFound(path)


def _str(body: dict[str, Any], key: str) -> str:
    value = body.get(key)
    if not isinstance(value, str):
        raise OperatorError(f"{key}: expected a string, got {type(value).__name__}")
    return value


def _int(value: str, key: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise OperatorError(f"{key}: expected an integer, got {value!r}") from None


class _Handler(BaseHTTPRequestHandler):
    console: ConsoleServer
    server_version = "m2hri-console"
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        log.debug("console %s: " + format, self.address_string(), *args)

    # -- checks ---------------------------------------------------------------------------------

    def _given_token(self, query: dict[str, str], header_only: bool) -> str:
        token = self.headers.get(TOKEN_HEADER, "")
        if not token and not header_only:
            token = query.get("token", "")
        return token

    def _token_ok(self, token: str) -> bool:
        return bool(token) and hmac.compare_digest(token.encode(), self.console.token.encode())

    def _refusal(self, method: str, query: dict[str, str]) -> tuple[HTTPStatus, str] | None:
        allowed = self.console.allowed_hosts()
        if allowed is not None and self.headers.get("Host", "") not in allowed:
            return HTTPStatus.FORBIDDEN, f"Host {self.headers.get('Host', '')!r} is not this console"
        if method == "POST":
            origin = self.headers.get("Origin")
            if origin is not None and origin != f"http://{self.headers['Host']}":
                return HTTPStatus.FORBIDDEN, f"cross-site request from {origin} refused"
            if self.headers.get("Sec-Fetch-Site", "same-origin") not in ("same-origin", "none"):
                return HTTPStatus.FORBIDDEN, "cross-site request refused"
            if not self._token_ok(self._given_token(query, header_only=True)):
                return (
                    HTTPStatus.UNAUTHORIZED,
                    f"state changes need the console token in the {TOKEN_HEADER} header",
                )
            if self.headers.get("Content-Type", "").split(";")[0].strip() != "application/json":
                return HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "send the request body as application/json"
        elif not self.console.loopback and not self._token_ok(self._given_token(query, header_only=False)):
            return (
                HTTPStatus.UNAUTHORIZED,
                "this console is bound beyond loopback: open it with ?token=<operator token>",
            )
        return None

    # -- responses --------------------------------------------------------------------------------

    def _send(self, status: HTTPStatus, body: bytes, content_type: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("X-Frame-Options", "DENY")
        self.send_header(
            "Content-Security-Policy",
            "default-src 'self'; img-src 'self' data:; "
            "style-src 'self' 'unsafe-inline'; script-src 'self' 'unsafe-inline'; frame-ancestors 'none'",
        )
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: HTTPStatus, data: Any) -> None:
        self._send(status, json.dumps(data, default=str).encode(), "application/json")

    def _error(self, status: HTTPStatus, message: str) -> None:
        self._json(status, {"error": message})

    def _route(self, method: str, handler: Callable[[str, dict[str, str]], None]) -> None:
        split = urlsplit(self.path)
        query = {k: v[0] for k, v in parse_qs(split.query).items()}
        refusal = self._refusal(method, query)
        if refusal is not None:
            self._error(*refusal)
            return
        try:
            handler(split.path, query)
        except OperatorError as exc:
            self._error(HTTPStatus.BAD_REQUEST, str(exc))
        except NotFound:
            self._error(HTTPStatus.NOT_FOUND, f"no such {method} endpoint: {split.path}")
        except TimeoutError as exc:
            self._error(HTTPStatus.GATEWAY_TIMEOUT, str(exc))
        except (BrokenPipeError, ConnectionResetError):
            pass

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        self._route("GET", self._get)

    def do_POST(self) -> None:  # noqa: N802 - http.server's name
        self._route("POST", self._post)

    def _get(self, path: str, query: dict[str, str]) -> None:
        console = self.console
        if path == "/":
            page = resources.files("m2hri_edge.console").joinpath("page.html").read_text(encoding="utf-8")
            self._send(
                HTTPStatus.OK,
                page.replace("__CONSOLE_TOKEN__", console.token).encode(),
                "text/html; charset=utf-8",
            )
        elif path == "/events":
            self._events(_int(self.headers.get("Last-Event-ID") or query.get("after", "0"), "after"))
        elif path == "/api/study/report" and console.study is not None:
            report = console.study.report(query.get("block", ""))
            self._send(HTTPStatus.OK, report.read_bytes(), "text/plain; charset=utf-8")
        elif path.startswith("/twin/") and path.endswith(".png"):
            png = console.twin.png(path[len("/twin/") : -len(".png")])
            if png is None:
                self._error(HTTPStatus.NOT_FOUND, "this session runs without the twin (twin.enabled = false)")
            else:
                self._send(HTTPStatus.OK, png, "image/png")
        else:
            self._json(HTTPStatus.OK, console.get(path, query))

    def _post(self, path: str, query: dict[str, str]) -> None:
        length = _int(self.headers.get("Content-Length", "0"), "Content-Length")
        if length > MAX_BODY_BYTES:
            self._error(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"request body over {MAX_BODY_BYTES} bytes")
            return
        raw = self.rfile.read(length) if length else b"{}"
        try:
            body = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            self._error(HTTPStatus.BAD_REQUEST, f"request body is not JSON: {exc}")
            return
        if not isinstance(body, dict):
            self._error(HTTPStatus.BAD_REQUEST, "request body must be a JSON object")
            return
        self._json(HTTPStatus.OK, self.console.post(path, body))

    def _events(self, after: int) -> None:
        """Server-sent events: the kept history above ``after``, then live events until the page goes."""
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.close_connection = True
        sub = self.console.hub.subscribe(after)
        try:
            while not self.console._stopping.is_set():
                event = sub.get(KEEPALIVE_S)
                if event is None:
                    if sub.closed:
                        break
                    self.wfile.write(b": keep-alive\n\n")
                else:
                    seq, kind, payload = event
                    self.wfile.write(f"id: {seq}\nevent: {kind}\ndata: {json.dumps(payload)}\n\n".encode())
                self.wfile.flush()
        finally:
            self.console.hub.unsubscribe(sub)
