"""``m2hri train ...``: models the project trains itself (on ``../shared/train``, never on eval data)."""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

from m2hri_edge.cli import help_handler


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
    addr.set_defaults(func=_addressee)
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
        examples = load_training_examples(args.data)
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
                      val_limit=args.val_limit, trainable_layers=args.layers, block=args.block)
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
    report["command"] = (
        "m2hri " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("m2hri") else " ".join(sys.argv)
    )
    (args.out / "training.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(report["validation"][-1] if report["validation"] else {}, indent=2))
    return 0
