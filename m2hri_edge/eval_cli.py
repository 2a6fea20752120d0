"""``m2hri eval ...``: measurements on external data. Each stage adds its own subcommand."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

# priors for cues the dev data does not contain (nobody in it faces a robot or has a personality),
# and for names, whose dev-data signal is an artefact (see coordination.evaluation.NOT_FITTED)
_PRIORS = {"facing": 1.0, "volunteer": 0.5, "named": 2.0, "other_named": -2.0}


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("eval", help="measure a stage on external evaluation data")
    sub = parser.add_subparsers(dest="eval_command", metavar="WHAT")
    coord = sub.add_parser("coordination", help="fit and measure the coordinator on the addressee / hospital dev data")
    coord.add_argument("--data", required=True, type=Path, help="the eval/coordination folder")
    coord.add_argument("--config", default="configs/twin-ci.toml", help="config naming the embedder and chat model")
    coord.add_argument("--limit", type=int, default=None, help="turns per task, from the start of each file (quick run)")
    coord.add_argument("--fit", action="store_true", help="write fitted weights and tau")
    coord.add_argument("--out", default="configs/coordinator_weights.toml", help="weights file to write with --fit")
    coord.add_argument("--llm", action="store_true", help="also compute the chat model's probability feature (slow)")
    coord.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    coord.set_defaults(func=_coordination)
    for module_name, fn in (("m2hri_edge.memory.evaluation", "register_eval"),
                            ("m2hri_edge.study.evaluation", "register_eval"),
                            ("m2hri_edge.study.replies", "register_eval")):
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module_name.startswith(exc.name):
                raise
            continue
        getattr(module, fn)(sub)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def _coordination(args: argparse.Namespace) -> int:
    from m2hri_edge.backends.factory import make_chat_backend, make_embedder
    from m2hri_edge.config import load_config
    from m2hri_edge.coordination.evaluation import (
        cross_validate,
        featurize_all,
        fit,
        load_cases,
        make_coordinator,
        report,
        stderr_progress,
    )

    if not args.data.is_dir():
        print(f"error: --data {args.data} is not a folder", file=sys.stderr)
        return 2
    if args.limit is not None and args.limit < 1:
        print(f"error: --limit must be at least 1, got {args.limit}", file=sys.stderr)
        return 2
    cfg = load_config(args.config)
    start = time.perf_counter()
    try:
        cases = load_cases(args.data, limit=args.limit)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    chat = make_chat_backend(cfg.llm) if args.llm else None
    coordinator = make_coordinator(make_embedder(cfg.embed), chat=chat)
    print(f"{len(cases)} turns from {args.data} (limit {args.limit or 'none'}"
          f"{', with the chat model' if chat else ''})", file=sys.stderr)
    items = featurize_all(coordinator, cases, chat=chat, progress=stderr_progress)
    pred = cross_validate(items, coordinator, priors=_PRIORS, progress=stderr_progress)
    figures = {"turns": len(items), "embedder": cfg.embed.model, "limit": args.limit,
               "folds": "5, by dialogue / conversation (two-way: contiguous blocks)", **report(items, pred)}
    if args.fit:
        model = fit(items, priors=_PRIORS)
        hospital = figures.get("hospital", {}).get("coordinator", {})
        two_way = figures.get("two_way", {}).get("coordinator", {})
        implicit = figures.get("irc", {}).get("implicit", {})
        model = replace(model, provenance={
            "fitted_by": "m2hri eval coordination --fit" + (" --llm" if args.llm else "") +
                         (f" --limit {args.limit}" if args.limit else ""),
            "data": "eval/coordination: addressee_2way_dev.jsonl + addressee_irc_dev.jsonl + hri_hospital_dev",
            "turns": len(items),
            "embedder": cfg.embed.model,
            "tau_rule": "best silence F1 on the hospital turns among the taus answering >= 90% of those addressed",
            "cv_two_way_right_only": round(two_way.get("right_only", 0.0), 4),
            "cv_irc_implicit_right_only": round(implicit.get("right_only", 0.0), 4),
            "cv_hospital_answer_recall": round(hospital.get("answer_recall", 0.0), 4),
            "cv_hospital_silence_precision": round(hospital.get("silence_precision", 0.0), 4),
            "priors": ", ".join(f"{k}={v}" for k, v in _PRIORS.items()) + " (not in the dev data; set by hand)",
        })
        model.save(args.out, header="Coordinator calibration. Regenerate with the command in [provenance].fitted_by\n"
                                    "and --data pointing at eval/coordination.")
        figures["fitted"] = {"tau": model.tau, "respond_bias": round(model.respond_bias, 3),
                             "respond_weights": {k: round(v, 3) for k, v in model.respond.items()},
                             "address_weights": {k: round(v, 3) for k, v in model.address.items()}}
        print(f"wrote {args.out}", file=sys.stderr)
    figures["seconds"] = round(time.perf_counter() - start, 1)
    text = json.dumps(figures, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n", encoding="utf-8")
    return 0
