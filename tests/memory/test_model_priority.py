"""The shared model's lock: the planner (foreground) goes before memory writes (background)."""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
from memory_fakes import scripted_chat

from m2hri_edge.backends.base import ChatResult, Message
from m2hri_edge.backends.model_lock import ModelLock, background_priority, is_background
from m2hri_edge.config import MemoryConfig
from m2hri_edge.memory import AgentMemory, MemoryTurn


def _wait_until(cond: Any, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.005)


def test_foreground_waiter_goes_before_an_earlier_background_waiter() -> None:
    lock = ModelLock()
    order: list[str] = []

    def take(name: str, background: bool) -> None:
        if background:
            with background_priority(), lock:
                order.append(name)
        else:
            with lock:
                order.append(name)

    lock.acquire()  # a call in flight
    bg = threading.Thread(target=take, args=("memory", True))
    bg.start()
    time.sleep(0.05)  # the memory write waits first
    fg = threading.Thread(target=take, args=("planner", False))
    fg.start()
    _wait_until(lambda: lock.foreground_waiting == 1)
    lock.release()
    fg.join(5)
    bg.join(5)
    assert order == ["planner", "memory"]


def test_background_runs_when_no_foreground_waits_and_priority_is_per_thread() -> None:
    lock = ModelLock()
    seen: list[bool] = []

    def worker() -> None:
        with background_priority():
            seen.append(is_background())
            with lock:
                pass
        seen.append(is_background())

    t = threading.Thread(target=worker)
    t.start()
    t.join(5)
    assert not t.is_alive(), "a background caller must get an idle lock"
    assert seen == [True, False]
    assert not is_background(), "the flag belongs to the thread that set it"
    with pytest.raises(RuntimeError):
        lock.release()


class _LockedSlowChat:
    """A chat model behind a :class:`ModelLock` whose every call takes ``call_s`` (like one generation)."""

    def __init__(self, inner: Any, call_s: float) -> None:
        self.inner = inner
        self.call_s = call_s
        self.lock = ModelLock()
        self.memory_started = threading.Event()
        self.log: list[tuple[str, float, float]] = []  # (who, start, end)

    def chat(self, messages: Sequence[Message], **kwargs: Any) -> ChatResult:
        who = "memory" if is_background() else "planner"
        with self.lock:
            start = time.monotonic()
            if who == "memory":
                self.memory_started.set()
            time.sleep(self.call_s)
            result = self.inner.chat(messages, **kwargs) if who == "memory" else ChatResult(text="{}")
            self.log.append((who, start, time.monotonic()))
            return result


def test_memory_writes_delay_a_planner_call_by_at_most_the_call_in_flight(
    tmp_path: Path, embedder: Any
) -> None:
    """Both robots' memories write through one model, so a write is always waiting when the planner asks."""
    call_s = 0.2
    chat = _LockedSlowChat(scripted_chat(lambda line: [(f"{line} (fact)", 4)]), call_s)
    cfg = MemoryConfig(long_term=True, data_dir=str(tmp_path), fsync=False)
    memories = [
        AgentMemory(name, cfg, embedder=embedder, chat=chat, session_id="s1") for name in ("Nova", "Iris")
    ]
    try:
        waits = []
        for round_ in range(3):
            for memory in memories:
                for t in range(3):
                    memory.remember(
                        MemoryTurn("alice", "s1", 10 * round_ + t, f"I like colour number {round_}{t}")
                    )
            assert chat.memory_started.wait(5)
            time.sleep(call_s / 2)  # the planner asks in the middle of a write, with the other one waiting
            asked = time.monotonic()
            chat.chat([Message("user", "plan the next turn")])
            waits.append(chat.log[-1][1] - asked)
            for memory in memories:
                assert memory.flush(30)
            chat.memory_started.clear()
    finally:
        for memory in memories:
            memory.close()
    extracted = {c["messages"][-1].content for c in chat.inner.calls if "facts" in c["schema"]["properties"]}
    assert len(extracted) == 9, "every queued turn still reaches the controller (once for both robots)"
    # at most the one memory call running when the planner asked, never the writes waiting behind it
    assert max(waits) <= call_s * 1.25, f"planner waited {max(waits):.3f} s (one memory call is {call_s} s)"


@pytest.mark.model
def test_real_llama_model_serves_the_planner_before_queued_memory_calls() -> None:
    from m2hri_edge.backends.factory import make_chat_backend
    from m2hri_edge.config import LLMConfig

    try:
        chat = make_chat_backend(LLMConfig(model="smollm2-135m-instruct-q4_1", n_ctx=512))
    except Exception as exc:  # noqa: BLE001 - missing model or llama.cpp: skip with the fix
        pytest.skip(f"smollm2-135m not usable ({exc}); run `m2hri models install smollm2-135m-instruct-q4_1`")
    ask = [Message("user", "Count from one to twenty in words.")]
    done: list[float] = []

    def writer() -> None:
        with background_priority():
            for _ in range(3):
                chat.chat(ask, max_tokens=24)
                done.append(time.monotonic())

    writers = [threading.Thread(target=writer) for _ in range(2)]
    for w in writers:
        w.start()
    _wait_until(lambda: chat._lock._held)  # a memory call is running, the other writer waits
    time.sleep(0.05)
    asked = time.monotonic()
    result = chat.chat(ask, max_tokens=4)
    started = time.monotonic() - result.latency_s
    for w in writers:
        w.join(120)
    assert len(done) == 6
    finished_before = sum(asked < t < started for t in done)
    assert finished_before <= 1, (
        f"the planner waited for {finished_before} memory calls, not just the one running"
    )
