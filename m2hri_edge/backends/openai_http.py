"""A chat backend for an OpenAI-compatible HTTP server shared by several sessions.

Labs with several robot pairs run one inference server (llama.cpp's ``llama-server``,
llama-cpp-python's ``python -m llama_cpp.server``, vLLM) and point every session at it; see
docs/SHARED-SERVER.md. Only the standard library is used, so a session that talks to a server needs
neither llama.cpp nor torch for its chat model.
"""

from __future__ import annotations

import http.client
import json
import math
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Literal, TypeVar

from m2hri_edge.backends.base import BackendError, ChatResult, Message

_T = TypeVar("_T")
SchemaFormat = Literal["auto", "json_schema", "json_object"]
# a tokenizer route: path, request body for a text, token count from the reply
_TokenizeRoute = tuple[str, Callable[[str], dict[str, Any]], Callable[[dict[str, Any]], int]]

# statuses worth resending: the server is overloaded or restarting, not refusing this request
_RETRY_STATUSES = frozenset({429, 500, 502, 503, 504})
_MAX_BACKOFF_S = 8.0


class _Retryable(Exception):
    """One attempt failed in a way another attempt may not (connection refused, 5xx)."""


class _Rejected(BackendError):
    """The server answered 4xx: the request itself is wrong, so it is never resent."""

    def __init__(self, message: str, status: int) -> None:
        super().__init__(message)
        self.status = status


def _server_message(body: bytes) -> str:
    """The human part of an error body: OpenAI's ``error.message``, FastAPI's ``detail``, or the text."""
    text = body.decode("utf-8", errors="replace").strip()
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        return text[:500]
    if isinstance(data, dict):
        err = data.get("error")
        if isinstance(err, dict) and err.get("message"):
            return str(err["message"])[:500]
        if isinstance(err, str):
            return err[:500]
        if "detail" in data:
            return json.dumps(data["detail"])[:500]
    return text[:500]


class OpenAIHTTPChat:
    """POSTs to ``{url}/v1/chat/completions``, retrying connection errors and 5xx with backoff.

    Schemas are sent the way the server understands: ``schema_format="json_schema"`` is the OpenAI
    form (``llama-server``, vLLM), ``"json_object"`` puts the schema beside ``{"type": "json_object"}``
    (llama-cpp-python's server, which refuses the OpenAI form as a validation error; ``llama-server``
    takes both). ``"auto"`` sends the OpenAI form and, when the server refuses it (400, 422, or an
    error naming ``response_format``), switches to the other for the rest of the session. A read
    timeout is not retried: the server is still working on the request, and a resend would queue a
    duplicate behind it.

    Example:
        >>> chat = OpenAIHTTPChat("http://127.0.0.1:8080", "qwen", timeout_s=30, retries=2)
        >>> chat.chat([Message("user", "Say hi")], schema={"type": "object"}, max_tokens=16).text
        '{"say": "hi"}'
    """

    def __init__(
        self,
        url: str,
        model: str,
        *,
        timeout_s: float = 60.0,
        retries: int = 2,
        backoff_s: float = 0.5,
        api_key: str = "",
        schema_format: SchemaFormat = "auto",
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not url.startswith(("http://", "https://")):
            raise BackendError(f"llm.url must start with http:// or https://, got {url!r}")
        base = url.rstrip("/")
        # both "http://host:8080" and the OpenAI-style "http://host:8080/v1" name the same server
        self.url = base[: -len("/v1")] if base.endswith("/v1") else base
        self.model = model
        self.timeout_s = timeout_s
        self.retries = retries
        self.backoff_s = backoff_s
        self.schema_format: SchemaFormat = schema_format
        self._api_key = api_key
        self._sleep = sleep
        # found on the first count_tokens call: which tokenizer route this server offers, if any
        self._tokenize_route: _TokenizeRoute | None = None
        self._tokenize_probed = False

    # -- HTTP -----------------------------------------------------------------------------------

    def _open(self, path: str, body: dict[str, Any]) -> http.client.HTTPResponse:
        """Sends one request and returns the open response.

        Failures come out as ``_Retryable`` (refused connection, 5xx), ``_Rejected`` (4xx) or a
        ``BackendError`` naming the timeout.
        """
        headers = {"Content-Type": "application/json"}
        if self._api_key:
            headers["Authorization"] = f"Bearer {self._api_key}"
        url = self.url + path
        req = urllib.request.Request(url, data=json.dumps(body).encode(), headers=headers, method="POST")
        try:
            return urllib.request.urlopen(req, timeout=self.timeout_s)
        except urllib.error.HTTPError as exc:
            message = _server_message(exc.read())
            # llama-cpp-python's server answers a request that fails its validation with 500, not 422:
            # the same request would fail again, so it is a refusal, not a reason to resend
            if exc.code in _RETRY_STATUSES and "validation error" not in message:
                raise _Retryable(f"HTTP {exc.code}: {message}") from exc
            raise _Rejected(
                f"chat server {url} refused the request (HTTP {exc.code}): {message}", exc.code
            ) from exc
        except urllib.error.URLError as exc:
            if isinstance(exc.reason, TimeoutError):
                raise self._timed_out(path) from exc
            raise _Retryable(str(exc.reason)) from exc
        except TimeoutError as exc:
            raise self._timed_out(path) from exc
        except (ConnectionError, http.client.HTTPException) as exc:
            # the server closed the connection before its reply (a restart, a crash)
            raise _Retryable(f"{type(exc).__name__}: {exc}") from exc

    def _attempt(self, path: str, body: dict[str, Any]) -> dict[str, Any]:
        with self._open(path, body) as resp:
            try:
                raw = resp.read()
            except TimeoutError as exc:
                raise self._timed_out(path) from exc
            except (ConnectionError, http.client.HTTPException) as exc:
                raise _Retryable(f"{type(exc).__name__}: {exc}") from exc
        try:
            data = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise BackendError(
                f"chat server {self.url + path} sent a reply that is not JSON: {raw[:200]!r}"
            ) from exc
        if not isinstance(data, dict):
            raise BackendError(f"chat server {self.url + path} sent an unexpected reply: {str(data)[:200]}")
        return data

    def _timed_out(self, path: str) -> BackendError:
        return BackendError(
            f"chat server {self.url + path} sent no reply within llm.timeout_s = {self.timeout_s} s"
        )

    def _retrying(self, path: str, send: Callable[[], _T]) -> _T:
        """``send()``, repeated up to ``retries`` more times after connection errors and 5xx."""
        last = ""
        for attempt in range(self.retries + 1):
            if attempt:
                self._sleep(min(self.backoff_s * 2 ** (attempt - 1), _MAX_BACKOFF_S))
            try:
                return send()
            except _Retryable as exc:
                last = str(exc)
        raise BackendError(
            f"chat server {self.url + path} failed after {self.retries + 1} attempt(s): {last} "
            f"(is the server running at llm.url = {self.url!r}?)"
        )

    def _post(self, path: str, body: dict[str, Any]) -> dict[str, Any]:
        return self._retrying(path, lambda: self._attempt(path, body))

    # -- tokens ---------------------------------------------------------------------------------

    def count_tokens(self, text: str) -> int:
        """Tokens of ``text`` from the server's tokenizer; 4 characters a token where it has none.

        The OpenAI protocol has no tokenizer route; llama-cpp-python's server has
        ``/extras/tokenize/count``, llama-server ``/tokenize`` with ``content``, vLLM ``/tokenize``
        with ``prompt``. The first that answers is used from then on.
        """
        if not self._tokenize_probed:
            self._tokenize_route = self._find_tokenize_route()
            self._tokenize_probed = True
        if self._tokenize_route is None:
            return len(text) // 4 + 1
        path, make_body, read = self._tokenize_route
        try:
            return read(self._post(path, make_body(text)))
        except (KeyError, TypeError, ValueError) as exc:
            raise BackendError(f"chat server {self.url + path} sent an unexpected token count") from exc

    def _find_tokenize_route(self) -> _TokenizeRoute | None:
        """The first tokenizer route the server answers; a server that is down raises, not guesses."""
        for route in self._tokenize_routes():
            path, make_body, read = route
            try:
                read(self._post(path, make_body("hello")))
            except (_Rejected, KeyError, TypeError, ValueError):
                continue
            return route
        return None

    def _tokenize_routes(self) -> list[_TokenizeRoute]:
        return [
            (
                "/extras/tokenize/count",
                lambda t: {"input": t, "model": self.model},
                lambda d: int(d["count"]),
            ),
            ("/tokenize", lambda t: {"content": t, "add_special": False}, lambda d: len(d["tokens"])),
            (
                "/tokenize",
                lambda t: {"model": self.model, "prompt": t, "add_special_tokens": False},
                lambda d: int(d["count"]),
            ),
        ]

    # -- chat -----------------------------------------------------------------------------------

    @staticmethod
    def _response_format(schema: dict[str, Any], form: SchemaFormat) -> dict[str, Any]:
        if form == "json_object":
            return {"type": "json_object", "schema": schema}
        return {"type": "json_schema", "json_schema": {"name": "reply", "schema": schema, "strict": True}}

    def _with_schema(
        self, body: dict[str, Any], schema: dict[str, Any] | None, send: Callable[[dict[str, Any]], _T]
    ) -> _T:
        """``send(body)`` with the schema in the form this server takes (see the class docstring)."""
        if schema is None:
            return send(body)
        # read once: callers on other threads may switch it while this request is out
        form = self.schema_format
        try:
            return send({**body, "response_format": self._response_format(schema, form)})
        except _Rejected as exc:
            if form != "auto" or (exc.status not in (400, 422) and "response_format" not in str(exc)):
                raise
            self.schema_format = "json_object"
            try:
                return send({**body, "response_format": self._response_format(schema, "json_object")})
            except _Rejected as second:
                raise BackendError(
                    f"{second} (the OpenAI json_schema form was refused too: {exc}; "
                    "set llm.schema_format to the form this server takes)"
                ) from second

    def stream(
        self,
        messages: Sequence[Message],
        *,
        schema: dict[str, Any] | None = None,
        max_tokens: int = 256,
        temperature: float = 0.0,
    ) -> Iterator[str]:
        """Yields the reply as the server sends it (server-sent events).

        Retries happen only before the first piece: once text was handed out, a resend would repeat
        it. ``llm.timeout_s`` bounds each wait for the next piece. Closing the iterator closes the
        connection, which is how an OpenAI-compatible server learns to stop generating.
        """
        path = "/v1/chat/completions"
        body = {"model": self.model, "messages": [m.to_dict() for m in messages], "max_tokens": max_tokens,
                "temperature": temperature, "stream": True}
        resp = self._with_schema(body, schema, lambda b: self._retrying(path, lambda: self._open(path, b)))
        with resp:
            try:
                for line in resp:
                    piece = _sse_piece(line, self.url + path)
                    if piece is None:
                        return
                    if piece:
                        yield piece
            except TimeoutError as exc:
                raise self._timed_out(path) from exc
            except (ConnectionError, http.client.HTTPException) as exc:
                raise BackendError(f"chat server {self.url + path} dropped the stream: {exc}") from exc

    def chat(
        self,
        messages: Sequence[Message],
        *,
        schema: dict[str, Any] | None = None,
        max_tokens: int = 256,
        temperature: float = 0.0,
        top_logprobs: int = 0,
    ) -> ChatResult:
        body: dict[str, Any] = {
            "model": self.model,
            "messages": [m.to_dict() for m in messages],
            "max_tokens": 1 if top_logprobs else max_tokens,
            "temperature": temperature,
        }
        if top_logprobs:
            body["logprobs"] = True
            body["top_logprobs"] = top_logprobs
        start = time.perf_counter()
        out = self._with_schema(body, schema, lambda b: self._post("/v1/chat/completions", b))
        try:
            choice = out["choices"][0]
            text = choice["message"].get("content") or ""
        except (KeyError, IndexError, TypeError, AttributeError) as exc:
            raise BackendError(f"chat server {self.url} sent an unexpected reply: {str(out)[:200]}") from exc
        usage = out.get("usage") or {}
        return ChatResult(
            # grammar-constrained output can trail whitespace until max_tokens (llama-cpp-python #637)
            text=text.strip(),
            prompt_tokens=int(usage.get("prompt_tokens", 0)),
            completion_tokens=int(usage.get("completion_tokens", 0)),
            latency_s=time.perf_counter() - start,
            first_token_logprobs=_first_logprobs(choice),
            finish_reason=str(choice.get("finish_reason") or "stop"),
        )


def _sse_piece(line: bytes, url: str) -> str | None:
    """The text in one server-sent-events line: "" for blank or non-data lines, None at the end."""
    text = line.decode("utf-8", errors="replace").strip()
    if not text.startswith("data:"):
        return ""
    data = text[len("data:"):].strip()
    if data == "[DONE]":
        return None
    try:
        event = json.loads(data)
        if "error" in event:
            raise BackendError(f"chat server {url} failed while streaming: {_server_message(data.encode())}")
        choices = event.get("choices") or [{}]
        return (choices[0].get("delta") or {}).get("content") or ""
    except (json.JSONDecodeError, AttributeError, TypeError) as exc:
        raise BackendError(
            f"chat server {url} sent a stream event that is not a chat chunk: {data[:200]!r}"
        ) from exc


def _first_logprobs(choice: dict[str, Any]) -> dict[str, float]:
    """Top log-probabilities at the first generated position; equal token texts add up."""
    content = (choice.get("logprobs") or {}).get("content") or []
    out: dict[str, float] = {}
    if not content:
        return out
    for alt in content[0].get("top_logprobs") or []:
        token, lp = str(alt["token"]), float(alt["logprob"])
        out[token] = math.log(math.exp(out[token]) + math.exp(lp)) if token in out else lp
    return out

