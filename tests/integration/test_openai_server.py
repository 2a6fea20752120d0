"""The shared-server backend against a real llama-cpp-python server on loopback (the 135M model).

One server process serves the whole module, started the way docs/SHARED-SERVER.md starts it, with an
API key, so every request here also proves the key reaches the server.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
import tomllib
import urllib.request
from pathlib import Path

import jsonschema
import pytest

from m2hri_edge.backends.base import BackendError, Message
from m2hri_edge.backends.openai_http import OpenAIHTTPChat

from .conftest import CI_CONFIG, PLUMBING, REPO, _resolve

pytestmark = [pytest.mark.model, pytest.mark.slow]

KEY = "loopback-test-key"
READY_TIMEOUT_S = 120.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_ready(url: str, proc: subprocess.Popen, log: Path) -> None:
    """Polls /v1/models until the model is loaded; a server that exits fails the test with its log."""
    deadline = time.monotonic() + READY_TIMEOUT_S
    request = urllib.request.Request(url + "/v1/models", headers={"Authorization": f"Bearer {KEY}"})
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"llama_cpp.server exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
        try:
            with urllib.request.urlopen(request, timeout=2) as resp:
                if resp.status == 200:
                    return
        except OSError:
            time.sleep(0.3)
    pytest.fail(f"llama_cpp.server not ready after {READY_TIMEOUT_S} s:\n{log.read_text()[-3000:]}")


NUMERIC_BOUNDS = ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum")


def structural(schema: object) -> object:
    """The schema without numeric ranges: llama.cpp's JSON-schema grammar does not enforce them (the
    planner checks numbers itself, against the motion limits and in the twin)."""
    if isinstance(schema, dict):
        return {k: structural(v) for k, v in schema.items() if k not in NUMERIC_BOUNDS}
    if isinstance(schema, list):
        return [structural(v) for v in schema]
    return schema


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    pytest.importorskip("uvicorn", reason="the server extra is not installed: pip install -e '.[server]'")
    model = _resolve(PLUMBING)
    port = free_port()
    log = tmp_path_factory.mktemp("server") / "server.log"
    cmd = [sys.executable, "-m", "llama_cpp.server", "--model", str(model), "--model_alias", "smollm2",
           "--host", "127.0.0.1", "--port", str(port), "--n_threads", "2", "--n_threads_batch", "2",
           "--n_ctx", "2048", "--interrupt_requests", "False", "--api_key", KEY]
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_ready(url, proc, log)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.fixture
def chat(server):
    return OpenAIHTTPChat(server, "smollm2", timeout_s=60, api_key=KEY, retries=1)


def test_plain_chat_returns_generated_text(chat):
    result = chat.chat([Message("user", "Say hello in one short sentence.")], max_tokens=24)
    assert result.text and result.completion_tokens > 0 and result.prompt_tokens > 5
    assert result.finish_reason in ("stop", "length")


def test_schema_constrained_output_validates(chat):
    """The server's own json_schema refusal makes 'auto' switch to the json_object + schema form."""
    schema = {"type": "object", "properties": {
        "mood": {"type": "string", "enum": ["happy", "sad", "neutral"]},
        "level": {"type": "integer", "minimum": 1, "maximum": 5}}, "required": ["mood", "level"],
        "additionalProperties": False}
    result = chat.chat(
        [Message("user", "How do you feel today? Answer in JSON.")], schema=schema, max_tokens=40
    )
    jsonschema.validate(json.loads(result.text), structural(schema))
    assert chat.schema_format == "json_object"


def test_the_planners_action_schema_is_followed(chat, twin_library):
    schema = twin_library.schema(max_actions=2)
    result = chat.chat([Message("system", "You are Nova, a friendly robot. Reply with actions."),
                        Message("user", "Hi Nova! Wave at me.")], schema=schema, max_tokens=120)
    jsonschema.validate(json.loads(result.text), structural(schema))


def test_streamed_reply_equals_the_whole_reply(chat, twin_library):
    schema = twin_library.schema(max_actions=2)
    msgs = [Message("system", "You are Orion, a calm robot."), Message("user", "Orion, say hello.")]
    pieces = list(chat.stream(msgs, schema=schema, max_tokens=80))
    assert len(pieces) > 3  # it came in pieces, not at the end
    whole = chat.chat(msgs, schema=schema, max_tokens=80)
    assert "".join(pieces).strip() == whole.text  # greedy: the same tokens either way
    jsonschema.validate(json.loads(whole.text), structural(schema))


def test_closing_a_stream_early_frees_the_server(chat):
    stream = chat.stream([Message("user", "Count from one to three hundred in words.")], max_tokens=600)
    next(stream)
    stream.close()
    start = time.perf_counter()
    chat.chat([Message("user", "Say hi.")], max_tokens=4)
    # had the server gone on generating the 600 tokens (about 6 s here), this call would wait behind it
    assert time.perf_counter() - start < 3.0


def test_probe_returns_first_token_logprobs(chat):
    result = chat.chat([Message("user", "Answer A or B. Which letter comes first?")], top_logprobs=5)
    assert 1 <= len(result.first_token_logprobs) <= 5
    assert all(lp <= 0.0 for lp in result.first_token_logprobs.values())
    assert result.completion_tokens == 1


def test_tokens_are_counted_by_the_servers_tokenizer(chat):
    from llama_cpp import Llama

    vocab = Llama(str(_resolve(PLUMBING)), vocab_only=True, verbose=False)
    text = "Orion, what do you like to do on weekends? I like painting."
    local = len(vocab.tokenize(text.encode(), add_bos=False, special=True))
    # the server's count route adds the BOS token when the model has one
    assert chat.count_tokens(text) in (local, local + 1)
    assert chat.count_tokens(text) != len(text) // 4 + 1


def test_a_wrong_api_key_is_a_clear_4xx_error(server):
    bad = OpenAIHTTPChat(server, "smollm2", api_key="wrong", retries=3)
    with pytest.raises(BackendError, match=r"HTTP 401.*Invalid API key") as err:
        bad.chat([Message("user", "hi")], max_tokens=2)
    assert server in str(err.value)


def test_a_prompt_beyond_the_context_is_a_4xx_error_with_the_servers_reason(chat):
    with pytest.raises(BackendError, match=r"HTTP 400.*context"):
        chat.chat([Message("user", "word " * 3000)], max_tokens=8)


def test_a_generation_longer_than_the_timeout_fails_in_time(server):
    slow = OpenAIHTTPChat(server, "smollm2", api_key=KEY, timeout_s=0.2, retries=2)
    # the schema's grammar holds the reply to at least 1,500 characters, several seconds of tokens:
    # asked in words only, the model sometimes answered in a dozen tokens, within the 0.2 s
    long_reply = {"type": "object", "properties": {"text": {"type": "string", "minLength": 1500}},
                  "required": ["text"]}
    start = time.perf_counter()
    with pytest.raises(BackendError, match="no reply within llm.timeout_s = 0.2 s"):
        slow.chat([Message("user", "Count from one to five hundred in words.")], schema=long_reply,
                  max_tokens=600)
    assert time.perf_counter() - start < 2.0


def test_concurrent_callers_share_the_server_and_each_get_their_own_answer(chat):
    schema = {"type": "object", "properties": {"n": {"type": "integer"}}, "required": ["n"]}
    answers: dict[int, object] = {}

    def ask(i: int) -> None:
        try:
            answers[i] = chat.chat([Message("user", f"Reply with JSON with n set to {i}.")], schema=schema,
                                   max_tokens=16)
        except BackendError as exc:
            answers[i] = exc

    threads = [threading.Thread(target=ask, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert sorted(answers) == [0, 1, 2, 3]
    for result in answers.values():
        assert not isinstance(result, BackendError), result
        jsonschema.validate(json.loads(result.text), schema)


def _server_config(tmp_path: Path, url: str, name: str) -> Path:
    """configs/twin-ci.toml with its [llm] table pointing at the server (the rest unchanged)."""
    text = CI_CONFIG.read_text()
    start = text.index("[llm]")
    end = text.index("\n[", start + 1)
    llm = (
        f'[llm]\nbackend = "openai_http"\nurl = "{url}"\nmodel = "smollm2"\napi_key_env = "M2HRI_TEST_KEY"\n'
        "max_tokens = 96\ntimeout_s = 120\n"
    )
    text = text[:start] + llm + text[end:]
    # its own robots' side too: two nao_clients sharing one command journal or key folder would race
    assert 'keys_dir = "data/keys"' in text
    text = text.replace(
        'keys_dir = "data/keys"',
        f'keys_dir = "{tmp_path / name / "keys"}"\nstate_dir = "{tmp_path / name / "nao_client"}"',
    )
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    tomllib.loads(path.read_text())
    return path


SCRIPT = """name: two turns
sessions:
  - user_id: alex
    turns:
      - say: "Hi Nova! Nice to meet you."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, what do you like to do on weekends?"
        addressed: [Orion]
        expect: [Orion]
"""


def test_two_whole_sessions_run_at_once_against_one_server(server, tmp_path):
    """`m2hri run` twice at the same time, each its own robots, twin and bridge, one model server."""
    script = tmp_path / "two.yaml"
    script.write_text(SCRIPT)
    env = {**os.environ, "M2HRI_TEST_KEY": KEY}
    procs = []
    for name in ("pair1", "pair2"):
        cmd = [
            sys.executable,
            "-m",
            "m2hri_edge.cli",
            "run",
            "--config",
            str(_server_config(tmp_path, server, name)),
            "--script",
            str(script),
            "--runs-dir",
            str(tmp_path / name),
            "--quiet",
        ]
        procs.append(subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True))
    outputs = [p.communicate(timeout=400) for p in procs]
    for name, proc, (_out, err) in zip(("pair1", "pair2"), procs, outputs, strict=True):
        assert proc.returncode == 0, f"{name}: {err[-3000:]}"
        (transcript,) = (tmp_path / name).glob("*/transcript.jsonl")
        records = [json.loads(line) for line in transcript.read_text().splitlines()]
        decisions = [r for r in records if r["type"] == "decision"]
        assert [d["decision"]["selected"] for d in decisions] == [["Nova"], ["Orion"]], name
        assert sum(r["type"] == "policy" for r in records) == 2, name
