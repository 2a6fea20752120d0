"""``m2hri bench loop``: per-turn latency by stage over a fixed scripted conversation.

(``bench roofline`` lives in :mod:`m2hri_edge.evaluation.roofline`.)

Runs a scenario (default ``scenarios/demo.yaml``, repeated ``--rounds`` times) through the real
session with the twin validating, and reports p50/p95 per stage, the time from the user's input to
the first action being ready, generation speed of the chat model, and peak RSS, as JSON and as a
Markdown table for docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from m2hri_edge.backends.base import ChatResult, Message, PrefillChat, PrefixCache
from m2hri_edge.cli import help_handler, print_json
from m2hri_edge.evaluation import roofline


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser("bench", help="benchmarks (writes JSON; prints a Markdown table)")
    sub = parser.add_subparsers(dest="bench_command", metavar="WHAT")
    loop = sub.add_parser("loop", help="per-turn latency by stage over a scripted conversation")
    loop.add_argument("--config", default="configs/twin-ci.toml")
    loop.add_argument("--model", default=None, help="override llm.model (a manifest name or a GGUF path)")
    loop.add_argument("--threads", type=int, default=2)
    loop.add_argument("--script", type=Path, default=Path("scenarios/demo.yaml"))
    loop.add_argument(
        "--rounds", type=int, default=2, help="times the scenario is repeated (one session each)"
    )
    loop.add_argument("--limit", type=int, default=None, help="stop after this many turns in all")
    loop.add_argument("--prompt-cache-mb", type=int, default=None, help="override llm.prompt_cache_mb")
    loop.add_argument(
        "--pause-s",
        type=float,
        default=0.0,
        help="idle seconds before each turn: the robot's speech and the user's next utterance, which "
        "take time with real robots and people (0: turns back to back)",
    )
    loop.add_argument(
        "--ablate",
        action="store_true",
        help="also run with each latency measure switched off in turn (same process, same model)",
    )
    loop.add_argument("--only", action="append", default=None, metavar="WORDS",
                      help="with --ablate: only the variants whose label contains WORDS (repeatable); "
                           "the order check always runs")
    loop.add_argument("--json", type=Path, default=None)
    loop.set_defaults(func=_loop)
    cache = sub.add_parser("cache", help="planner call time with and without the KV-state cache")
    cache.add_argument("--config", default="configs/twin-ci.toml")
    cache.add_argument("--model", default=None)
    cache.add_argument("--cache-mb", type=int, default=256)
    cache.add_argument("--turns", type=int, default=4)
    cache.set_defaults(func=_cache)
    roofline.register(sub)
    parser.set_defaults(func=help_handler(parser))


def _cache(args: argparse.Namespace) -> int:
    """Two agents alternating, as in a conversation; each call is one constrained planner call."""
    from m2hri_edge.backends.llama_cpp import LlamaCppChat
    from m2hri_edge.config import load_config
    from m2hri_edge.models import resolve
    from m2hri_edge.planning import ActionLibrary, Planner, PlanRequest
    from m2hri_edge.types import Observation

    cfg = load_config(args.config)
    path = resolve(args.model or cfg.llm.model)
    library = ActionLibrary.from_twin()
    lines = ["Hi there!", "What do you like?", "Tell me about cats.", "Bye now.", "Any plans?", "Why?"]
    report: dict[str, Any] = {"model": path.name}
    for mb in (0, args.cache_mb):
        chat = LlamaCppChat(path, n_ctx=cfg.llm.n_ctx, n_threads=cfg.llm.n_threads, prompt_cache_mb=mb)
        planner = Planner(chat, library, cfg.planner, n_ctx=cfg.llm.n_ctx, max_tokens=cfg.llm.max_tokens)
        times = []
        for text in (lines * 4)[: args.turns]:
            for a in cfg.agents:
                request = PlanRequest(Observation(a.name, 1, "user", text), (), "", ("X",))
                msgs = planner.messages(a.name, a.personality, request, 60)
                result = chat.chat(msgs, schema=library.schema(max_actions=3), max_tokens=30)
                times.append(round(result.latency_s, 2))
        report[f"cache_{mb}mb_s"] = times
        report[f"cache_{mb}mb_p50_after_first_turn"] = float(np.median(times[len(cfg.agents):]))
    print(json.dumps(report, indent=2))
    return 0


class MeteredChat:
    """Wraps a chat backend and records tokens and time of every call."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.calls: list[dict[str, float]] = []

    def count_tokens(self, text: str) -> int:
        return self.inner.count_tokens(text)

    def chat(self, messages: Sequence[Message], **kwargs: Any) -> ChatResult:
        result = self.inner.chat(messages, **kwargs)
        self.calls.append({"prompt": result.prompt_tokens, "completion": result.completion_tokens,
                           "s": result.latency_s, "probe": float(bool(kwargs.get("top_logprobs")))})
        return result

    def stream(self, messages: Sequence[Message], **kwargs: Any) -> Iterator[str]:
        """Passes the inner stream through, counting its pieces (one per token for llama.cpp)."""
        if not hasattr(self.inner, "stream"):  # a backend that cannot stream hands out its whole reply
            kwargs.pop("top_logprobs", None)
            yield self.chat(messages, **kwargs).text
            return
        yield from self._metered(self.inner.stream(messages, **kwargs))

    def _metered(self, pieces: Iterable[str], *, given: int = 0) -> Iterator[str]:
        """Passes a stream's pieces through and records the
        call; its first ``given`` pieces were not generated."""
        start = time.perf_counter()
        n = 0
        try:
            for piece in pieces:
                n += 1
                yield piece
        finally:
            self.calls.append(
                {
                    "prompt": 0.0,
                    "completion": max(n - given, 0),
                    "s": time.perf_counter() - start,
                    "probe": 0.0,
                }
            )


class _MeteredPrefill:
    """Metering of ``stream_after`` (``PrefillChat``), for a backend that has it."""

    inner: Any
    _metered: Any

    def stream_after(self, prefix: str, messages: Sequence[Message], **kwargs: Any) -> Iterator[str]:
        """Passes the continuation through, counting its
        generated pieces (the prefix, yielded first, is not)."""
        yield from self._metered(self.inner.stream_after(prefix, messages, **kwargs), given=1)


class _MeteredWarm:
    """``warm`` (``PrefixCache``) passed through, for a backend that has it."""

    inner: Any

    def warm(self, messages: Sequence[Message]) -> None:
        self.inner.warm(messages)


def metered(inner: Any) -> MeteredChat:
    """The metering wrapper with exactly the optional capabilities of ``inner``.

    The session decides from the backend's capabilities whether to stream from an opening and whether to
    pre-evaluate prompts; a wrapper lacking one would measure a session users never run.
    """
    mixins = tuple(m for m, protocol in ((_MeteredPrefill, PrefillChat), (_MeteredWarm, PrefixCache))
                   if isinstance(inner, protocol))
    cls = type("MeteredChat", (*mixins, MeteredChat), {}) if mixins else MeteredChat
    return cls(inner)


def percentiles(values: Sequence[float]) -> dict[str, float]:
    if not values:
        return {}
    arr = np.asarray(values, dtype=float)
    return {"p50": float(np.percentile(arr, 50)), "p95": float(np.percentile(arr, 95)), "n": len(values)}


def generation_speed(chat: Any, *, prompt_tokens: int = 400, gen_tokens: int = 128) -> dict[str, float]:
    """Prompt and generation tokens/s, measured the way OFFLINE-STACK.md did (400 in, 128 out)."""
    from m2hri_edge.backends.base import Message

    words = " ".join(f"w{i}" for i in range(prompt_tokens // 2))
    msgs = [Message("user", f"Here are words: {words}. Count to one hundred in words, separated by commas.")]
    # the first call evaluates the (new) prompt; the second finds it in the KV cache, so its time is
    # generation alone
    first = chat.chat(msgs, max_tokens=1)
    full = chat.chat(msgs, max_tokens=gen_tokens)
    return {
        "prompt_tokens": first.prompt_tokens,
        "prompt_tok_s": first.prompt_tokens / max(first.latency_s, 1e-6),
        "gen_tokens": full.completion_tokens,
        "gen_tok_s": full.completion_tokens / max(full.latency_s, 1e-6),
    }


# each variant switches off one latency measure, so its effect on the p50 shows alone
ABLATIONS: tuple[tuple[str, dict[str, dict[str, Any]]], ...] = (
    ("no streaming (whole policy, then execute)", {"planner": {"stream": False}}),
    ("no speech-first opening in the prompt", {"planner": {"speech_first": False}}),
    ("no turn-taking cue", {"session": {"turn_cue": False}}),
    ("recall before the coordinator", {"session": {"concurrent_recall": False}}),
    ("no prompt pre-evaluation between turns", {"planner": {"prewarm": False}}),
    ("no KV prompt cache", {"llm": {"prompt_cache_mb": 0}}),
    ("stock grammar sampler (whole vocabulary filtered every token)", {"llm": {"checked_greedy": False}}),
)


def _loop(args: argparse.Namespace) -> int:
    chosen = [(label, change) for label, change in ABLATIONS
              if not args.only or any(words in label for words in args.only)]
    if args.only and not chosen:
        print(f"error: --only {args.only} matches no variant; they are: "
              + "; ".join(label for label, _ in ABLATIONS), file=sys.stderr)
        return 2
    from m2hri_edge.backends.factory import make_chat_backend, make_embedder
    from m2hri_edge.config import load_config
    from m2hri_edge.planning.actions import ActionLibrary
    from m2hri_edge.scenario import load_scenario
    from m2hri_edge.session import Components

    overrides: dict[str, dict[str, Any]] = {"llm": {"n_threads": args.threads}}
    if args.model:
        overrides["llm"]["model"] = args.model
    if args.prompt_cache_mb is not None:
        overrides["llm"]["prompt_cache_mb"] = args.prompt_cache_mb
    try:
        from m2hri_edge.preflight import check_runtime

        cfg = load_config(args.config, overrides)
        scenario = load_scenario(args.script, {a.name for a in cfg.agents})
        check_runtime(cfg)  # before any model loads
    except ValueError as exc:  # ConfigError and ScenarioError
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    chat = metered(make_chat_backend(cfg.llm))
    embedder = make_embedder(cfg.embed)
    library = ActionLibrary.from_twin(cfg.planner.max_speech_chars)
    load_s = time.perf_counter() - t0
    run = _run_rounds(cfg, Components(chat, embedder, library), scenario, args)
    speed = generation_speed(chat.inner)
    report = {
        "command": "m2hri bench loop " + " ".join(sys.argv[3:]) if len(sys.argv) > 3 else "m2hri bench loop",
        "model": cfg.llm.model,
        "threads": args.threads,
        "prompt_cache_mb": cfg.llm.prompt_cache_mb,
        "machine": f"{platform.machine()} {platform.processor() or ''} {_cpus()} CPUs".strip(),
        "load_s": load_s,
        **run,
        **speed,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    if args.ablate:
        report["ablations"] = {}
        for label, change in chosen:
            variant = load_config(
                args.config, {k: {**overrides.get(k, {}), **v} for k, v in {**overrides, **change}.items()}
            )
            # a fresh model instance per variant: KV states cached by an earlier variant's identical
            # prompts would otherwise make every later variant look warm
            vchat = metered(make_chat_backend(variant.llm))
            print(f"ablation: {label}", file=sys.stderr)
            report["ablations"][label] = _run_rounds(
                variant, Components(vchat, embedder, library), scenario, args
            )
            del vchat
        # measured again last, the baseline shows how much of a difference is only the order
        print("ablation: everything on, again", file=sys.stderr)
        report["ablations"]["everything on, again (order check)"] = _run_rounds(
            cfg, Components(metered(make_chat_backend(cfg.llm)), embedder, library), scenario, args)
    print_json(report, args.json)
    print(markdown_row(report), file=sys.stderr)
    if args.ablate:
        print(ablation_table(report), file=sys.stderr)
    return 0


def _run_rounds(cfg: Any, components: Any, scenario: Any, args: argparse.Namespace) -> dict[str, Any]:
    """Runs the scenario ``args.rounds`` times; stage percentiles, split by how the turn was decided."""
    from m2hri_edge.session_cli import open_runtime

    chat = components.chat
    chat.calls.clear()
    stages: dict[str, list[float]] = {}
    per_plan: list[float] = []
    turns = 0
    mark = time.perf_counter()
    session, cleanup = open_runtime(cfg, None, echo=None, components=components)
    try:
        # as `m2hri run` does: the first turn comes once the system prompts are evaluated
        session.ready()
        ready_s = time.perf_counter() - mark
        for r in range(args.rounds):
            for scripted in scenario.sessions:
                session.reset(scripted.user_id)
                for turn in scripted.turns:
                    if args.limit is not None and turns >= args.limit:
                        break
                    if args.pause_s:
                        time.sleep(args.pause_s)  # the robot still talking, then the user's next line
                    result = session.turn(turn.say, user_id=scripted.user_id)
                    turns += 1
                    # the latency targets differ for turns where a robot was named
                    kind = "named" if result.decision.rule == "name" else "other"
                    for k, v in result.timings.items():
                        stages.setdefault(k, []).append(v)
                        if k in ("first_action", "first_speech", "cue"):
                            stages.setdefault(f"{k}_{kind}", []).append(v)
                    per_plan.extend(a.plan_s for a in result.answers)
                    print(f"round {r + 1} turn {turns}: {result.timings.get('total', 0):.1f}s "
                          f"{', '.join(result.speakers) or 'nobody'}", file=sys.stderr)
    finally:
        cleanup()
    plan_calls = [c for c in chat.calls if not c["probe"]]
    plans = max(len(per_plan), 1)
    return {
        "turns": turns,
        "stream": cfg.planner.stream,
        # the opening is in the prompt only with a backend that can continue one (llama.cpp)
        "speech_first": bool(
            cfg.planner.stream and cfg.planner.speech_first and isinstance(chat, PrefillChat)
        ),
        "turn_cue": cfg.session.turn_cue,
        "concurrent_recall": cfg.session.concurrent_recall,
        "prewarm": cfg.planner.prewarm,
        "checked_greedy": cfg.llm.backend == "llama_cpp" and cfg.llm.checked_greedy,
        "pause_s": args.pause_s,
        "ready_s": ready_s,
        "stages_s": {k: percentiles(v) for k, v in stages.items()},
        "plan_s": percentiles(per_plan),
        "planner_calls": len(plan_calls),
        "planner_calls_per_plan": len(plan_calls) / plans,
        "planner_completion_tokens": percentiles([c["completion"] for c in plan_calls]),
        "coordinator_probes": len(chat.calls) - len(plan_calls),
    }


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0))


def ablation_table(r: dict[str, Any]) -> str:
    """p50 of the latency stages with everything on, then with one measure off at a time."""

    def p50(run: dict[str, Any], stage: str) -> str:
        v = run["stages_s"].get(stage)
        return f"{v['p50']:.2f}" if v else "-"

    rows = [
        "| variant | ready | cue | first action named / other "
        "| first speech named / other | total | calls per plan |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, run in [("everything on", r), *r.get("ablations", {}).items()]:
        rows.append(
            f"| {label} | {run.get('ready_s', float('nan')):.1f} | {p50(run, 'cue')} "
            f"| {p50(run, 'first_action_named')} / {p50(run, 'first_action_other')} "
            f"| {p50(run, 'first_speech_named')} / {p50(run, 'first_speech_other')} | {p50(run, 'total')} "
            f"| {run['planner_calls_per_plan']:.2f} |"
        )
    return "\n".join(rows)


def markdown_row(r: dict[str, Any]) -> str:
    s = r["stages_s"]

    def cell(name: str) -> str:
        v = s.get(name)
        return f"{v['p50']:.2f} / {v['p95']:.2f}" if v else "-"

    return (
        f"| {r['model']} | {r['turns']} | {cell('coordinator')} "
        f"| {cell('planner')} | {cell('first_action')} | "
        f"{cell('execution')} | {cell('total')} | {r['prompt_tok_s']:.0f} "
        f"| {r['gen_tok_s']:.1f} | {r['peak_rss_mb']:.0f} |"
    )
