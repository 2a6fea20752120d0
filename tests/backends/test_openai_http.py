"""OpenAIHTTPChat against small HTTP servers on loopback that answer as a failing server would.

These pin down the error paths (5xx, 4xx, refused connections, silence) exactly; the same backend
against a real llama-cpp-python server is tested in tests/integration/test_openai_server.py.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from m2hri_edge.backends.base import BackendError, Message
from m2hri_edge.backends.factory import make_chat_backend
from m2hri_edge.backends.openai_http import OpenAIHTTPChat
from m2hri_edge.config import ConfigError, LLMConfig, config_from_dict

HI = [Message("user", "hi")]


def completion(text: str, **choice: object) -> dict:
    return {
        "choices": [{"message": {"role": "assistant", "content": text}, "finish_reason": "stop", **choice}],
        "usage": {"prompt_tokens": 5, "completion_tokens": 2},
    }


class Scripted:
    """A loopback server that answers each POST with the next (status, body) and records requests."""

    def __init__(
        self, replies: list[tuple[int, object]], answer: Callable[[dict], tuple[int, object]] | None = None
    ) -> None:
        self.replies = list(replies)
        self.answer = answer
        self.requests: list[tuple[str, dict, dict]] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 - http.server's name
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append((self.path, body, dict(self.headers)))
                if outer.answer is not None:
                    status, reply = outer.answer(body)
                else:
                    status, reply = outer.replies.pop(0) if len(outer.replies) > 1 else outer.replies[0]
                data = reply.encode() if isinstance(reply, str) else json.dumps(reply).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *args: object) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        threading.Thread(
            target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        ).start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def scripted() -> Iterator:
    made: list[Scripted] = []

    def make(*replies: tuple[int, object]) -> Scripted:
        made.append(Scripted(list(replies)))
        return made[-1]

    yield make
    for s in made:
        s.close()


def no_sleep(_: float) -> None:
    pass


def test_5xx_is_retried_with_doubling_backoff_then_succeeds(scripted):
    server = scripted(
        (503, {"error": {"message": "loading model"}}), (502, "bad gateway"), (200, completion("ok"))
    )
    waits: list[float] = []
    chat = OpenAIHTTPChat(server.url, "m", retries=2, backoff_s=0.25, sleep=waits.append)
    result = chat.chat(HI, max_tokens=4)
    assert result.text == "ok" and result.completion_tokens == 2
    assert len(server.requests) == 3 and waits == [0.25, 0.5]


def test_5xx_after_all_retries_names_url_attempts_and_last_message(scripted):
    server = scripted((500, {"error": {"message": "CUDA out of memory"}}))
    chat = OpenAIHTTPChat(server.url, "m", retries=2, sleep=no_sleep)
    with pytest.raises(BackendError) as err:
        chat.chat(HI)
    msg = str(err.value)
    assert server.url + "/v1/chat/completions" in msg and "3 attempt" in msg and "CUDA out of memory" in msg
    assert len(server.requests) == 3


def test_4xx_is_not_retried_and_carries_the_servers_message(scripted):
    server = scripted((400, {"error": {"message": "Requested tokens (9000) exceed context window of 2048"}}))
    chat = OpenAIHTTPChat(server.url, "m", retries=3, sleep=no_sleep)
    with pytest.raises(BackendError, match=r"HTTP 400.*exceed context window") as err:
        chat.chat(HI)
    assert server.url in str(err.value) and len(server.requests) == 1


def test_connection_refused_fails_clearly_after_the_retries():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    waits: list[float] = []
    chat = OpenAIHTTPChat(f"http://127.0.0.1:{port}", "m", retries=2, backoff_s=0.1, sleep=waits.append)
    with pytest.raises(BackendError, match="refused") as err:
        chat.chat(HI)
    assert f"127.0.0.1:{port}" in str(err.value) and "is the server running" in str(err.value)
    assert waits == [0.1, 0.2]


def test_a_server_that_never_answers_times_out_without_a_resend():
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(4)  # accepts connections (the kernel does), never reads or replies
        url = f"http://127.0.0.1:{listener.getsockname()[1]}"
        chat = OpenAIHTTPChat(url, "m", timeout_s=0.3, retries=3, sleep=no_sleep)
        start = time.perf_counter()
        with pytest.raises(BackendError, match=r"no reply within llm.timeout_s = 0.3 s"):
            chat.chat(HI)
        assert time.perf_counter() - start < 1.5  # one attempt, not four


def test_api_key_goes_in_the_bearer_header_and_url_may_end_in_v1(scripted):
    server = scripted((200, completion("ok")))
    OpenAIHTTPChat(server.url + "/v1/", "m", api_key="s3cret").chat(HI)
    path, _, headers = server.requests[0]
    assert path == "/v1/chat/completions" and headers["Authorization"] == "Bearer s3cret"
    OpenAIHTTPChat(server.url, "m").chat(HI)
    assert "Authorization" not in server.requests[1][2]


def test_auto_schema_format_falls_back_to_json_object_once_when_refused(scripted):
    schema = {"type": "object", "properties": {"a": {"type": "integer"}}, "required": ["a"]}
    server = scripted((422, {"detail": [{"msg": "Input should be 'text' or 'json_object'"}]}),
                      (200, completion('{"a": 1}')))
    chat = OpenAIHTTPChat(server.url, "m")
    assert chat.chat(HI, schema=schema).text == '{"a": 1}'
    chat.chat(HI, schema=schema)
    formats = [body["response_format"] for _, body, _ in server.requests]
    assert formats[0]["type"] == "json_schema" and formats[0]["json_schema"]["schema"] == schema
    assert formats[1] == formats[2] == {"type": "json_object", "schema": schema}


def test_a_validation_error_sent_as_500_is_a_refusal_and_switches_the_schema_form(scripted):
    """llama-cpp-python's server reports its request validation errors as HTTP 500."""
    refusal = {"error": {"message": "1 validation error: ('body', 'response_format', 'type') Input should be "
                                    "'text' or 'json_object'"}}
    server = scripted((500, refusal), (200, completion("{}")))
    waits: list[float] = []
    chat = OpenAIHTTPChat(server.url, "m", retries=2, sleep=waits.append)
    assert chat.chat(HI, schema={"type": "object"}).text == "{}"
    assert waits == [] and len(server.requests) == 2 and chat.schema_format == "json_object"


def test_concurrent_callers_all_fall_back_when_one_switched_the_form_first():
    """Four threads send the refused form at once; each must retry in the accepted one."""
    refusal = {
        "error": {"message": "1 validation error: response_format.type: Input should be 'json_object'"}
    }
    server = Scripted([], answer=lambda body: (200, completion("{}")) if body["response_format"]["type"]
                      == "json_object" else (500, refusal))
    chat = OpenAIHTTPChat(server.url, "m", sleep=no_sleep)
    barrier = threading.Barrier(4)
    results: list[object] = []

    def call() -> None:
        barrier.wait()
        try:
            results.append(chat.chat(HI, schema={"type": "object"}).text)
        except BackendError as exc:
            results.append(exc)

    threads = [threading.Thread(target=call) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    server.close()
    assert results == ["{}"] * 4


def test_a_fixed_schema_format_is_never_switched(scripted):
    server = scripted((422, {"detail": "no"}))
    chat = OpenAIHTTPChat(server.url, "m", schema_format="json_schema")
    with pytest.raises(BackendError, match="HTTP 422"):
        chat.chat(HI, schema={"type": "object"})
    assert len(server.requests) == 1


def test_probe_reads_first_position_logprobs_and_asks_for_one_token(scripted):
    top = [{"token": "A", "logprob": -0.1}, {"token": " B", "logprob": -2.5}, {"token": "A", "logprob": -3.0}]
    server = scripted((200, completion("A", logprobs={"content": [{"token": "A", "logprob": -0.1,
                                                                    "top_logprobs": top}]})))
    result = OpenAIHTTPChat(server.url, "m").chat(HI, max_tokens=8, top_logprobs=3)
    body = server.requests[0][1]
    assert body["max_tokens"] == 1 and body["logprobs"] is True and body["top_logprobs"] == 3
    assert result.first_token_logprobs[" B"] == -2.5
    # two alternatives that print the same add up: log(e^-0.1 + e^-3.0)
    assert result.first_token_logprobs["A"] == pytest.approx(-0.1 + math.log1p(math.exp(-2.9)))


def test_reply_without_choices_is_an_error_naming_the_server(scripted):
    server = scripted((200, {"object": "error"}))
    with pytest.raises(BackendError, match="unexpected reply"):
        OpenAIHTTPChat(server.url, "m").chat(HI)


def test_count_tokens_uses_the_first_tokenizer_route_the_server_has(scripted):
    server = scripted((404, {"detail": "Not Found"}), (200, {"tokens": [1, 2, 3]}), (200, {"tokens": [1, 2]}))
    chat = OpenAIHTTPChat(server.url, "m")
    assert chat.count_tokens("hello there") == 2  # probe with "hello" first, then the real text
    assert [p for p, _, _ in server.requests] == ["/extras/tokenize/count", "/tokenize", "/tokenize"]


def test_count_tokens_estimates_when_the_server_has_no_tokenizer(scripted):
    server = scripted((404, {"detail": "Not Found"}))
    chat = OpenAIHTTPChat(server.url, "m")
    assert chat.count_tokens("x" * 40) == 11
    assert chat.count_tokens("x" * 40) == 11 and len(server.requests) == 3  # probed once


def test_config_needs_a_url_for_openai_http_and_names_the_key():
    base = {"agents": [{"name": "A", "robot_id": "a", "personality": dict.fromkeys(
        ("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism"), 3)}]}
    with pytest.raises(ConfigError, match=r"x.toml: llm.url: .*openai_http"):
        config_from_dict({**base, "llm": {"backend": "openai_http"}}, "x.toml")
    with pytest.raises(ConfigError, match="llm.schema_format"):
        config_from_dict({**base, "llm": {"backend": "openai_http", "url": "http://h:1",
                                          "schema_format": "grammar"}}, "x.toml")


def test_factory_reads_the_key_from_the_named_environment_variable(monkeypatch):
    cfg = LLMConfig(
        backend="openai_http", url="http://127.0.0.1:1", api_key_env="M2HRI_TEST_KEY", http_retries=4
    )
    monkeypatch.delenv("M2HRI_TEST_KEY", raising=False)
    with pytest.raises(BackendError, match="M2HRI_TEST_KEY"):
        make_chat_backend(cfg)
    monkeypatch.setenv("M2HRI_TEST_KEY", "k")
    chat = make_chat_backend(cfg)
    assert isinstance(chat, OpenAIHTTPChat) and chat._api_key == "k" and chat.retries == 4


def sse(*pieces: str, done: bool = True) -> str:
    events = [json.dumps({"choices": [{"delta": {"role": "assistant"}}]})]
    events += [json.dumps({"choices": [{"delta": {"content": p}}]}) for p in pieces]
    events.append(json.dumps({"choices": [{"delta": {}, "finish_reason": "stop"}]}))
    return "".join(f"data: {e}\n\n" for e in events) + ("data: [DONE]\n\n" if done else "")


def test_stream_yields_the_pieces_in_order_and_sends_the_schema(scripted):
    server = scripted((503, "warming up"), (200, sse('{"a"', ": 1", "}")))
    chat = OpenAIHTTPChat(server.url, "m", schema_format="json_object", sleep=no_sleep)
    assert list(chat.stream(HI, schema={"type": "object"}, max_tokens=9)) == ['{"a"', ": 1", "}"]
    body = server.requests[-1][1]
    assert body["stream"] is True and body["max_tokens"] == 9
    assert body["response_format"] == {"type": "json_object", "schema": {"type": "object"}}
    assert len(server.requests) == 2  # the 503 was retried before anything was handed out


def test_stream_error_event_is_a_backend_error(scripted):
    server = scripted((200, 'data: {"error": {"message": "kv cache full"}}\n\n'))
    with pytest.raises(BackendError, match="kv cache full"):
        list(OpenAIHTTPChat(server.url, "m").stream(HI))
