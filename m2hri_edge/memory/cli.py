"""``m2hri memory show|search|export|forget|reembed|bench``: an operator's view of agents' memories."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from m2hri_edge.cli import help_handler


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds the ``memory`` command group."""
    parser = subparsers.add_parser(
        "memory", help="inspect, search, export or forget agents' long-term memory"
    )
    sub = parser.add_subparsers(dest="memory_command", metavar="WHAT")
    for add in (_add_show, _add_search, _add_export, _add_forget, _add_reembed, _add_bench):
        add(sub)
    parser.set_defaults(func=help_handler(parser))


def _common(p: argparse.ArgumentParser, *, agent: bool = True) -> None:
    """The options every memory command reads its store by."""
    p.add_argument("--config", default=None, help="config file (its [memory] data_dir and [embed] model)")
    p.add_argument(
        "--data-dir", default=None, help="memory folder (overrides the config's memory.data_dir)"
    )
    if agent:
        p.add_argument("--agent", required=True, help="agent name (its folder under the data dir)")


def _add_show(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``memory show``."""
    show = sub.add_parser("show", help="list an agent's memories (newest last)")
    _common(show)
    show.add_argument("--user", default=None, help="only memories about this user")
    show.add_argument("--history", action="store_true", help="include superseded memories")
    show.add_argument("--limit", type=int, default=50, help="at most this many (newest); 0 = all")
    show.set_defaults(func=_show)


def _add_search(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``memory search``."""
    search = sub.add_parser("search", help="what recall would return for a query")
    _common(search)
    search.add_argument("--user", required=True, help="the user scope to search")
    search.add_argument("query", help="the query text")
    search.add_argument("-k", type=int, default=None, help="number of hits (default: memory.top_k)")
    search.add_argument("--mode", choices=("hybrid", "dense", "lexical"), default="hybrid")
    search.add_argument(
        "--as-recall",
        action="store_true",
        help="rank as the agent's recall does: a question about the user is also ranked by the kind "
        "of preference it asks for (memory.kind_weight); prints the time taken",
    )
    search.set_defaults(func=_search)


def _add_export(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``memory export``."""
    export = sub.add_parser("export", help="write an agent's memories as JSON lines (no vectors)")
    _common(export)
    export.add_argument("--user", default=None, help="only memories about this user")
    export.add_argument("--out", type=Path, default=None, help="output file (default: stdout)")
    export.set_defaults(func=_export)


def _add_forget(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``memory forget``."""
    forget = sub.add_parser(
        "forget",
        help="remove everything about a user: every agent's memory and their turns in transcripts",
        description="Forgets a user in every agent's memory and redacts their turns from every transcript "
        "and study run under the runs folders. Exit 0: done everywhere; 3: forgotten where possible, "
        "the places left are named (a store another process holds open); 2: bad input.",
    )
    _common(forget, agent=False)
    forget.add_argument("--user", required=True, help="the user to forget")
    forget.add_argument("--runs-dir", type=Path, action="append", default=None,
                        help="folder of run transcripts and study runs to redact (repeatable; default: the "
                             "config's session.runs_dir)")
    forget.add_argument("--keep-transcripts", action="store_true",
                        help="only the memory stores: leave transcripts and study runs as they are")
    forget.set_defaults(func=_forget)


def _add_reembed(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``memory reembed``."""
    reembed = sub.add_parser("reembed", help="rebuild an agent's stores with the configured embedding model")
    _common(reembed)
    reembed.set_defaults(func=_reembed)


def _add_bench(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``memory bench``."""
    bench = sub.add_parser("bench", help="retrieval latency and ingest throughput at growing store sizes")
    bench.add_argument("--sizes", default="1000,10000,100000", help="comma-separated store sizes")
    bench.add_argument("--queries", type=int, default=200, help="queries per size")
    bench.add_argument("--dim", type=int, default=384, help="vector dimension")
    bench.add_argument("--index", choices=("auto", "flat", "hnsw", "ivf"), default="auto")
    bench.add_argument(
        "--backend",
        choices=("ours", "chroma", "both"),
        default="ours",
        help="our store, ChromaDB (the [chroma] extra) or both on the same vectors and queries",
    )
    bench.add_argument("--chroma-python", default=None,
                       help="a Python with chromadb, when it is not installed in this one")
    bench.add_argument("--chroma-budget-s", type=float, default=900.0,
                       help="ChromaDB stops ingesting after this many seconds and is measured where it got")
    bench.add_argument("--batch", type=int, default=1000, help="entries per write")
    bench.add_argument(
        "--ef-search",
        default="",
        help="comma-separated HNSW search depths to also measure the dense query at (HNSW sizes only)",
    )
    bench.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    bench.set_defaults(func=_bench)


def _settings(args: argparse.Namespace) -> tuple[Any, Any]:
    """(MemoryConfig, EmbedConfig) from --config / --data-dir."""
    import dataclasses

    from m2hri_edge.config import EmbedConfig, MemoryConfig, load_config

    if args.config:
        app = load_config(args.config)
        mem, emb = app.memory, app.embed
    else:
        mem, emb = MemoryConfig(), EmbedConfig()
    mem = dataclasses.replace(mem, long_term=True, data_dir=args.data_dir or mem.data_dir)
    return mem, emb


def _open(args: argparse.Namespace, *, embed: bool) -> Any:
    from m2hri_edge.memory.api import AgentMemory
    from m2hri_edge.memory.folders import list_agents

    mem, emb = _settings(args)
    if args.agent not in list_agents(mem.data_dir):
        known = ", ".join(list_agents(mem.data_dir)) or "none"
        raise SystemExit(f"error: no memory for agent {args.agent!r} under {mem.data_dir} (agents: {known})")
    embedder = None
    if embed:
        from m2hri_edge.backends.factory import make_embedder

        embedder = make_embedder(emb)
    return AgentMemory(args.agent, mem, embedder=embedder, chat=None, session_id="cli")


def _line(rec: Any) -> str:
    when = time.strftime("%Y-%m-%d %H:%M", time.gmtime(rec.created_at))
    flag = "" if rec.status == "active" else f" [{rec.status} by {rec.superseded_by}]"
    return f"{rec.id}  {when}  {rec.kind:<8}  user={rec.user_id}  imp={rec.importance:.2f}  {rec.text}{flag}"


def _show(args: argparse.Namespace) -> int:
    with _open(args, embed=False) as memory:
        recs = sorted(memory.records(args.user, include_history=args.history), key=lambda r: r.created_at)
        if args.limit:
            recs = recs[-args.limit :]
        for rec in recs:
            print(_line(rec))
        print(f"{len(recs)} memories shown; {json.dumps(memory.stats())}", file=sys.stderr)
    return 0


def _search(args: argparse.Namespace) -> int:
    with _open(args, embed=args.mode != "lexical") as memory:
        if args.as_recall:
            from m2hri_edge.perspective import asks_about_user

            if args.mode != "hybrid":
                raise SystemExit(
                    "--as-recall ranks as recall does, with both signals: leave --mode at hybrid"
                )
            about = asks_about_user(args.query)
            memory.search(args.query, args.user, k=args.k)  # loads the embedder and embeds the query
            # the first ranked call embeds the kinds' descriptions
            # and the statements; the second finds them cached
            for attempt in ("first", "again"):
                start = time.perf_counter()
                hits = memory.ranked(args.query, args.user, k=args.k, about_user=about)
                print(f"recall ({'ranked by kind' if about else 'not about the user'}), {attempt}: "
                      f"{(time.perf_counter() - start) * 1000:.1f} ms", file=sys.stderr)
        else:
            hits = memory.search(args.query, args.user, k=args.k, mode=args.mode)
        for h in hits:
            p = h.provenance
            kind = f"  kind{p['kind_affinity']:+.2f}" if "kind_affinity" in p else ""
            print(
                f"{h.score:6.3f}  {h.kind:<8}  dense#{p['dense_rank']} "
                f" bm25#{p['lexical_rank']}{kind}  {p['id']}  {h.text}"
            )
        if not hits:
            print(f"no memories of {args.user!r} match", file=sys.stderr)
    return 0


def _export(args: argparse.Namespace) -> int:
    with _open(args, embed=False) as memory:
        recs = memory.records(args.user, include_history=True)
        lines = [json.dumps(r.to_dict(), ensure_ascii=False) for r in recs]
    text = "\n".join(lines) + ("\n" if lines else "")
    if args.out:
        args.out.write_text(text, encoding="utf-8")
        print(f"wrote {len(lines)} memories to {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


PARTIAL_EXIT = 3  # forgotten where possible; what was left is named on stderr


def _forget(args: argparse.Namespace) -> int:
    from m2hri_edge.config import SessionConfig, load_config
    from m2hri_edge.memory.api import forget_user
    from m2hri_edge.memory.privacy import memory_dirs_under, redact_transcripts

    if not args.user.strip():
        print("error: --user: name the user to forget", file=sys.stderr)
        return 2
    not_dirs = [d for d in args.runs_dir or [] if d.exists() and not d.is_dir()]
    if not_dirs:
        print(f"error: --runs-dir {not_dirs[0]} is not a folder", file=sys.stderr)
        return 2
    mem, _ = _settings(args)
    runs = args.runs_dir or [
        Path((load_config(args.config).session if args.config else SessionConfig()).runs_dir)
    ]
    report = forget_user(mem.data_dir, args.user)
    for agent, n in report.removed.items():
        print(f"{agent}: removed {n} memories about {args.user!r}")
    if not report.removed and not report.locked:
        print(f"no agent memories under {mem.data_dir}")
    left = [_locked_line(agent, why, report.holders.get(agent, {})) for agent, why in report.locked.items()]
    left += [f"{agent}: not forgotten: {why}" for agent, why in report.failed.items()]
    if not args.keep_transcripts:
        main_dir = Path(mem.data_dir).resolve()
        for data_dir in memory_dirs_under(runs):
            if data_dir.resolve() == main_dir:
                continue
            inner = forget_user(data_dir, args.user)
            removed = sum(inner.removed.values())
            if removed:
                print(f"{data_dir}: removed {removed} memories about {args.user!r}")
            left += [_locked_line(a, why, inner.holders.get(a, {})) for a, why in inner.locked.items()]
            left += [f"{data_dir}: {a}: not forgotten: {why}" for a, why in inner.failed.items()]
        # a session holding a store open may still be appending to its transcript: leave that one for later
        redacted = redact_transcripts(runs, args.user, skip_unfinished=bool(left))
        for path, n in redacted.rewritten.items():
            print(f"{path}: redacted {n} lines of {args.user!r}'s turns")
        for video in redacted.videos_deleted:
            print(f"{video}: deleted (a video of {args.user!r}'s session)")
        left += [f"{path}: not redacted: {why}" for path, why in redacted.skipped.items()]
        if not redacted.rewritten:
            print(f"no transcript under {', '.join(map(str, runs))} mentions {args.user!r}")
    for line in left:
        print(f"error: {line}", file=sys.stderr)
    if left:
        print(
            f"error: {args.user!r} is not forgotten everywhere (see above); run this command again once the "
            f"sessions named have ended",
            file=sys.stderr,
        )
        return PARTIAL_EXIT
    return 0


def _locked_line(agent: str, why: str, holder: dict[str, Any]) -> str:
    """What could not be forgotten in ``agent``'s memory, and how to forget it anyway."""
    argv = holder.get("argv") or []
    if argv[1:2] == ["console"]:
        how = ("that session runs the operator console: use its Memory view, Forget this participant "
               "(POST /api/memory/forget), or end it and run this command again")
    elif argv[1:2] == ["run"]:
        how = "that is a running `m2hri run` session: end it (Ctrl-C) and run this command again"
    else:
        how = "close that process and run this command again"
    return f"{agent}: not forgotten: {why.removesuffix('; close it first')}; {how}"


def _reembed(args: argparse.Namespace) -> int:
    import dataclasses
    import shutil

    from m2hri_edge.backends.factory import make_embedder
    from m2hri_edge.memory.api import AgentMemory
    from m2hri_edge.memory.folders import agent_dir

    mem, emb = _settings(args)
    with _open(args, embed=False) as old:
        records = old.records(include_history=True)
    embedder = make_embedder(emb)
    src = agent_dir(mem.data_dir, args.agent)
    staging = Path(mem.data_dir) / f".reembed-{args.agent}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    tmp_cfg = dataclasses.replace(mem, data_dir=str(staging))
    with AgentMemory(args.agent, tmp_cfg, embedder=embedder, chat=None, session_id="reembed") as new:
        for rec in records:
            # history first would be deduplicated against its successor's identical text; add one by one
            new.stores[rec.kind].add([rec], embedder.embed([rec.index_text]))
    backup = src.with_name(f"{args.agent}.before-reembed-{int(time.time())}")
    src.rename(backup)
    (staging / args.agent).rename(src)
    shutil.rmtree(staging, ignore_errors=True)
    print(
        f"re-embedded {len(records)} memories of {args.agent} "
        f"with {embedder.model_id}; old stores kept in {backup}"
    )
    return 0


def _integers(text: str, option: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{option} {text!r}: expected comma-separated integers") from None


def _bench(args: argparse.Namespace) -> int:
    from m2hri_edge.evaluation.memory_bench import run_bench

    try:
        sizes = _integers(args.sizes, "--sizes")
        efs = _integers(args.ef_search, "--ef-search")
        result = run_bench(sizes, queries=args.queries, dim=args.dim, index=args.index, backend=args.backend,
                           chroma=args.chroma_python, chroma_budget_s=args.chroma_budget_s, batch=args.batch,
                           ef_search=efs)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0
