"""``m2hri eval ...``: measurements on external data. Each stage adds its own subcommand."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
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
    coord.add_argument("--limit", type=int, default=None, help="items per task (quick run)")
    coord.add_argument("--fit", action="store_true", help="write fitted weights and tau")
    coord.add_argument("--out", default="configs/coordinator_weights.toml", help="weights file to write with --fit")
    coord.add_argument("--llm", action="store_true", help="also compute the chat model's probability feature (slow)")
    coord.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    coord.set_defaults(func=_coordination)
    for module_name, fn in (("m2hri_edge.memory.evaluation", "register_eval"),
                            ("m2hri_edge.study.evaluation", "register_eval")):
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
    from m2hri_edge.coordination.evaluation import baselines, cross_validate, fit_model, load_items

    if not args.data.is_dir():
        print(f"error: --data {args.data} is not a folder", file=sys.stderr)
        return 2
    cfg = load_config(args.config)
    start = time.perf_counter()
    embedder = make_embedder(cfg.embed)
    chat = make_chat_backend(cfg.llm) if args.llm else None
    print(f"reading {args.data} (limit {args.limit or 'none'}{', with the chat model' if chat else ''}) ...",
          file=sys.stderr)
    items = load_items(args.data, embedder, limit=args.limit, chat=chat)
    cv = cross_validate(items)
    figures = {"items": len(items), **baselines(items), **{f"cv_{k}": v for k, v in cv.items()},
               "seconds": round(time.perf_counter() - start, 1)}
    if args.fit:
        model = fit_model(items, provenance={
            "fitted_by": "m2hri eval coordination --fit" + (" --llm" if args.llm else "") +
                         (f" --limit {args.limit}" if args.limit else ""),
            "data": "eval/coordination: addressee_2way_dev.jsonl + hri_hospital_dev",
            "items": len(items),
            "embedder": cfg.embed.model,
            "cv_addressee_accuracy": round(cv.get("addressee_accuracy", 0.0), 4),
            "cv_respond_accuracy": round(cv.get("respond_accuracy", 0.0), 4),
            "always_respond_accuracy": round(cv.get("always_respond_accuracy", 0.0), 4),
            "priors": ", ".join(f"{k}={v}" for k, v in _PRIORS.items()) + " (not in the dev data; set by hand)",
        })
        address = {**model.address, **_PRIORS}
        model = type(model)(model.respond, model.respond_bias, address, model.tau, model.provenance)
        model.save(args.out, header="Coordinator calibration. Regenerate with the command in [provenance].fitted_by\n"
                                    "and --data pointing at eval/coordination.")
        figures["tau"] = model.tau
        figures["respond_weights"] = {k: round(v, 3) for k, v in model.respond.items()}
        figures["address_weights"] = {k: round(v, 3) for k, v in model.address.items()}
        print(f"wrote {args.out}", file=sys.stderr)
    text = json.dumps(figures, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n", encoding="utf-8")
    return 0
