"""A scripted chat model for the memory controller's two JSON schemas."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from typing import Any

from m2hri_edge.backends.base import Message
from m2hri_edge.backends.fakes import ReplayChat


def scripted_chat(
    facts: Callable[[str], list[tuple[str, int]]],
    verdict: Callable[[str], tuple[str, str]] = lambda prompt: ("ADD", "none"),
) -> ReplayChat:
    """A chat model that answers the controller's two schemas from functions of the prompt."""

    def respond(messages: Sequence[Message], schema: dict[str, Any] | None) -> str:
        prompt = messages[-1].content
        assert schema is not None, "the controller always constrains the model with a schema"
        if "facts" in schema["properties"]:
            user_line = prompt.splitlines()[0]
            items = [{"fact": f, "importance": i} for f, i in facts(user_line)]
            return json.dumps({"facts": items, "episode_importance": 3})
        v, target = verdict(prompt)
        return json.dumps({"reasoning": "scripted", "verdict": v, "target": target})

    return ReplayChat(responder=respond)
