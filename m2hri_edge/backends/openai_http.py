"""A chat backend for a local OpenAI-compatible server (for example llama.cpp's llama-server).

Labs with several robot pairs can run one inference server and point every session at it.
"""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request
from collections.abc import Sequence
from typing import Any

from m2hri_edge.backends.base import BackendError, ChatResult, Message


class OpenAIHTTPChat:
    """POSTs to ``{url}/v1/chat/completions``; JSON schemas go in ``response_format``."""

    def __init__(self, url: str, model: str, *, timeout_s: float = 60.0) -> None:
        if not url.startswith(("http://", "https://")):
            raise BackendError(f"llm.url must start with http:// or https://, got {url!r}")
        self.url = url.rstrip("/")
        self.model = model
        self.timeout_s = timeout_s

    def _post(self, path: str, body: dict[str, Any]) -> dict[str, Any]:
        req = urllib.request.Request(
            self.url + path, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}
        )
        try:
            with urllib.request.urlopen(req, timeout=self.timeout_s) as resp:
                return json.loads(resp.read())
        except (urllib.error.URLError, TimeoutError, json.JSONDecodeError) as exc:
            raise BackendError(f"chat server {self.url} failed: {exc}") from exc

    def count_tokens(self, text: str) -> int:
        # the OpenAI protocol has no tokenizer endpoint; 4 characters a token is the usual estimate
        return len(text) // 4 + 1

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
            "max_tokens": max_tokens,
            "temperature": temperature,
        }
        if schema is not None:
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "reply", "schema": schema, "strict": True},
            }
        if top_logprobs:
            body["logprobs"] = True
            body["top_logprobs"] = top_logprobs
        start = time.perf_counter()
        out = self._post("/v1/chat/completions", body)
        try:
            choice = out["choices"][0]
            text = choice["message"].get("content") or ""
        except (KeyError, IndexError, TypeError) as exc:
            raise BackendError(f"chat server {self.url} sent an unexpected reply: {str(out)[:200]}") from exc
        first: dict[str, float] = {}
        content = (choice.get("logprobs") or {}).get("content") or []
        if content:
            first = {a["token"]: float(a["logprob"]) for a in content[0].get("top_logprobs", [])}
        usage = out.get("usage") or {}
        return ChatResult(
            text=text.strip(),
            prompt_tokens=int(usage.get("prompt_tokens", 0)),
            completion_tokens=int(usage.get("completion_tokens", 0)),
            latency_s=time.perf_counter() - start,
            first_token_logprobs=first,
            finish_reason=str(choice.get("finish_reason") or "stop"),
        )
