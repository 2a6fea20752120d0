"""The benchmark's metering wrapper must give the session the same choices the bare backend gives it."""

from __future__ import annotations

from m2hri_edge.backends.base import Message, PrefillChat, PrefixCache, StreamingChat
from m2hri_edge.backends.fakes import PrefillReplayChat, ReplayChat, WarmingPrefillChat
from m2hri_edge.evaluation.bench import metered


def test_the_wrapper_has_exactly_the_backends_optional_capabilities():
    # a wrapper without `warm` silently measured sessions that never pre-evaluated their prompts
    for inner in (ReplayChat(), PrefillReplayChat(), WarmingPrefillChat()):
        wrapped = metered(inner)
        assert isinstance(wrapped, StreamingChat)
        assert isinstance(wrapped, PrefillChat) == isinstance(inner, PrefillChat)
        assert isinstance(wrapped, PrefixCache) == isinstance(inner, PrefixCache)


def test_the_wrapper_passes_calls_through_and_counts_generated_pieces():
    inner = WarmingPrefillChat(['{"actions": [{"do": "speak", "text": "Hello there."}]}'], chunk_chars=4)
    wrapped = metered(inner)
    wrapped.warm([Message("system", "You are Nova.")])
    opening = '{"actions": [{"do": "speak", "text": "'
    text = "".join(wrapped.stream_after(opening, [Message("user", "hi")], schema={}))
    assert text == '{"actions": [{"do": "speak", "text": "Hello there."}]}'
    assert inner.warmed == [[Message("system", "You are Nova.")]]
    # the prefix is not generated: only the 4 pieces after it count
    assert wrapped.calls[-1]["completion"] == 4
