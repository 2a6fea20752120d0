"""``m2hri train ...``: models the project trains itself (on ``../shared/train``, never on eval data)."""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

from m2hri_edge.cli import help_handler, print_json


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser("train", help="train a model the project ships (CPU)")
    sub = parser.add_subparsers(dest="train_command", metavar="WHAT")
    addr = sub.add_parser("addressee", help="fine-tune the addressee model on addressee items")
    addr.add_argument(
        "--data", required=True, type=Path, help="folder with addressee_irc_train / 2way_train .jsonl.gz"
    )
    addr.add_argument(
        "--out", required=True, type=Path, help="output folder (checkpoint, adapter, training.json)"
    )
    addr.add_argument("--limit", type=int, default=None, help="training examples used (a seeded sample)")
    addr.add_argument("--epochs", type=int, default=1)
    addr.add_argument("--seed", type=int, default=0)
    addr.add_argument("--lr", type=float, default=2e-5)
    addr.add_argument("--batch", type=int, default=16)
    addr.add_argument("--block", type=int, default=8, help="contiguous examples kept together in a batch")
    addr.add_argument("--layers", type=int, default=3, help="top encoder layers fine-tuned and shipped")
    addr.add_argument("--val-limit", type=int, default=2000, help="validation examples scored")
    addr.add_argument(
        "--base", type=Path, default=None, help="base model folder (default: the installed all-minilm-l6-v2)"
    )
    addr.add_argument("--steps", type=int, default=None,
                      help="end at this step of the planned schedule and export (rerun with more to go on)")
    addr.add_argument("--threads", type=int, default=1, help="torch threads (the machine is shared)")
    addr.add_argument("--in-batch", action="store_true",
                      help="negatives: also the other items' candidates in the batch, not only its own")
    addr.add_argument("--named-two-way", action="store_true",
                      help="also the IRC replies that named their addressee, as two-candidate items with "
                           "the names removed (how the two-way evaluation set was made)")
    addr.add_argument("--context-names", choices=("keep", "strip"), default="keep",
                      help="strip: remove the 'name:' each context line opens with")
    addr.set_defaults(func=_addressee)
    coord = sub.add_parser(
        "coordinator", help="fit the coordinator's address weights on the training data's validation days",
        description="Featurizes the validation days of the training folder (days the addressee model was "
                    "not trained on) through Coordinator.features and refits the address part (which robot) "
                    "there; the respond part, tau and the priors are kept from --base-weights. Writes a "
                    "weights TOML for coordinator.weights_file; score it with `m2hri eval coordination "
                    "--weights FILE --no-refit`.")
    coord.add_argument("--data", required=True, type=Path,
                       help="training folder with addressee_irc_train / 2way_train .jsonl.gz")
    coord.add_argument("--out", required=True, type=Path, help="weights TOML to write")
    coord.add_argument("--base-weights", type=Path, default=None,
                       help="weights whose respond part and tau are kept (default: config's weights_file)")
    coord.add_argument("--config", default="configs/twin-ci.toml", help="config naming the embedder")
    coord.add_argument("--addressee-model", default=None,
                       help="trained addressee model (manifest name or file; default: config's; '' = none)")
    coord.add_argument("--limit", type=int, default=None, help="validation items per file (quick run)")
    coord.add_argument("--l2", type=float, default=1.0, help="L2 penalty of the address fit")
    coord.add_argument("--two-way-vocatives", choices=("keep", "strip"), default="keep",
                       help="strip: remove each two-way line's opening 'name:', as in the two-way eval set")
    coord.add_argument("--two-way", choices=("implicit", "named", "both"), default="named",
                       help="the two-candidate items fitted on: the two-way file's (implicit), the IRC "
                            "replies that named their addressee with the names removed (named), or both")
    coord.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    coord.set_defaults(func=_coordinator)
    parser.set_defaults(func=help_handler(parser))


def _check(args: argparse.Namespace) -> str | None:
    if args.steps is not None and args.steps < 1:
        return f"--steps must be at least 1, got {args.steps}"
    for name in ("epochs", "batch", "block", "layers", "threads", "val_limit"):
        if getattr(args, name) < 1:
            return f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}"
    if args.limit is not None and args.limit < args.batch:
        return f"--limit must be at least the batch size {args.batch}, got {args.limit}"
    if not args.lr > 0:
        return f"--lr must be positive, got {args.lr}"
    return None


def _base(args: argparse.Namespace) -> Path:
    if args.base is not None:
        return args.base
    from m2hri_edge.models import resolve

    return Path(resolve("all-minilm-l6-v2"))


def _addressee(args: argparse.Namespace) -> int:
    from m2hri_edge.coordination.addressee_data import DataError, load_training_examples, split

    problem = _check(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        examples = load_training_examples(args.data, named_two_way=args.named_two_way,
                                          context_vocatives=args.context_names == "keep")
    except DataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        base = _base(args)
    except Exception as exc:  # noqa: BLE001 - the model manager's errors name the model and the fix
        print(f"error: base model: {exc}", file=sys.stderr)
        return 2
    if not (base / "model.safetensors").is_file():
        print(f"error: --base {base} has no model.safetensors", file=sys.stderr)
        return 2
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    import torch

    from m2hri_edge.coordination.addressee_train import TrainConfig, sample, train

    torch.set_num_threads(args.threads)
    cfg = TrainConfig(epochs=args.epochs, batch=args.batch, lr=args.lr, seed=args.seed, limit=args.limit,
                      val_limit=args.val_limit, trainable_layers=args.layers, block=args.block,
                      in_batch=args.in_batch)
    train_set, val_set = split(examples)
    train_set = sample(train_set, args.limit, args.seed, args.block)
    val_set = sample(val_set, args.val_limit, args.seed, 1)
    print(f"{len(train_set)} training / {len(val_set)} validation examples from {args.data}; base {base}",
          file=sys.stderr)
    start = time.perf_counter()
    try:
        report = train(train_set, val_set, base, args.out, cfg, end_at=args.steps)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    report["wall_seconds"] = round(time.perf_counter() - start, 1)
    report["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    report["command"] = _command()
    (args.out / "training.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(report["validation"][-1] if report["validation"] else {}, indent=2))
    return 0


def _coordinator(args: argparse.Namespace) -> int:
    from m2hri_edge.evaluation import coordinator_fit

    if args.limit is not None and args.limit < 1:
        print(f"error: --limit must be at least 1, got {args.limit}", file=sys.stderr)
        return 2
    if not args.l2 > 0:
        print(f"error: --l2 must be positive, got {args.l2}", file=sys.stderr)
        return 2
    try:
        setup = coordinator_fit.prepare(args.config, args.base_weights, args.addressee_model)
        cases = coordinator_fit.load_validation_cases(args.data, limit=args.limit,
                                                      two_way=args.two_way,
                                                      two_way_vocatives=args.two_way_vocatives == "keep")
    except ValueError as exc:  # a bad config, data or weights file, or model: the message names it
        print(f"error: {exc}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    figures = coordinator_fit.run(setup, cases, args.out, l2=args.l2, command=_command(),
                                  two_way=args.two_way)
    figures["seconds"] = round(time.perf_counter() - start, 1)
    print_json(figures, args.json)
    return 0


def _command() -> str:
    return "m2hri " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("m2hri") else " ".join(sys.argv)
