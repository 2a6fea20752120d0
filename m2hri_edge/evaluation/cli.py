"""``m2hri eval ...``: measurements on external data. Each stage adds its own subcommand."""

from __future__ import annotations

import argparse
import hashlib
import importlib
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from m2hri_edge.datafiles import DataFileError, add_file_options, choose_inputs
from m2hri_edge.evaluation.coordination import PRIORS as _PRIORS

if TYPE_CHECKING:
    from m2hri_edge.config import AppConfig
    from m2hri_edge.coordination.coordinator import Coordinator
    from m2hri_edge.coordination.scoring import ScoreModel
    from m2hri_edge.evaluation.coordination import Item

from m2hri_edge.cli import help_handler, print_json

_COORDINATION_FILES = (
    (
        "--two-way",
        "two_way",
        "two-way addressee items, JSONL with context, speaker, text, candidates (two), addressee",
    ),
    (
        "--irc",
        "irc",
        "IRC reply-link addressee items, JSONL in the same format (2 or more candidates, explicit)",
    ),
    (
        "--hospital",
        "hospital",
        "hospital dialogues: a folder of .txt files or one, lines 'NN Speaker->Addressee: text @annotation$'",
    ),
)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from m2hri_edge.evaluation.coordination import STANDARD_FILES

    parser = subparsers.add_parser("eval", help="measure a stage on external evaluation data")
    sub = parser.add_subparsers(dest="eval_command", metavar="WHAT")
    coord = sub.add_parser(
        "coordination",
        help="fit and measure the coordinator on addressee / hospital data",
        description="Scores the coordinator on up to three sets: two-way addressee items, IRC reply links "
        "and hospital dialogues. Give the folder with the standard names (--data), files of any name "
        "(--two-way, --irc, --hospital; each overrides --data's), or both; a set not given is "
        "skipped. By default the weights are refitted out of fold (5 folds by dialogue); --weights "
        "FILE also scores that weights file as it is, and --no-refit scores only the weights "
        "(--weights, else the config's weights_file), fitting nothing; their figures are under "
        "given_weights in the JSON.",
    )
    coord.add_argument(
        "--data",
        type=Path,
        default=None,
        help="a folder holding " + ", ".join(STANDARD_FILES.values()) + " (the eval/coordination layout)",
    )
    add_file_options(coord, _COORDINATION_FILES)
    coord.add_argument(
        "--weights",
        type=Path,
        default=None,
        metavar="FILE",
        help="a coordinator weights TOML (like configs/coordinator_weights.toml) scored as it is, "
        "no refit, beside the out-of-fold figures",
    )
    coord.add_argument(
        "--no-refit",
        action="store_true",
        help="fit nothing: score only the weights (--weights, else the config's weights_file)",
    )
    coord.add_argument(
        "--config", default="configs/twin-ci.toml", help="config naming the embedder and chat model"
    )
    coord.add_argument(
        "--limit", type=int, default=None, help="turns per task, from the start of each file (quick run)"
    )
    coord.add_argument("--fit", action="store_true", help="write fitted weights and tau")
    coord.add_argument(
        "--out", default="configs/coordinator_weights.toml", help="weights file to write with --fit"
    )
    coord.add_argument(
        "--llm", action="store_true", help="also compute the chat model's probability feature (slow)"
    )
    coord.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    coord.add_argument(
        "--addressee-model",
        default=None,
        help="trained addressee model (manifest name or file; default: the config's; '' = none)",
    )
    coord.add_argument(
        "--balance",
        choices=("equal", "minimax"),
        default="equal",
        help="address fit: each set weighs the same (equal), or the weighting whose weaker set "
        "beats its best single feature by most (minimax)",
    )
    coord.add_argument("--latency-turns", type=int, default=200, help="two-way turns timed through decide()")
    coord.set_defaults(func=_coordination)
    for module_name, fn in (
        ("m2hri_edge.evaluation.memory", "register_eval"),
        ("m2hri_edge.evaluation.personality", "register_eval"),
        ("m2hri_edge.study.replies", "register_eval"),
    ):
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module_name.startswith(exc.name):
                raise
            continue
        getattr(module, fn)(sub)
    parser.set_defaults(func=help_handler(parser))


def _coordination(args: argparse.Namespace) -> int:
    from m2hri_edge.backends.base import BackendError
    from m2hri_edge.backends.factory import make_chat_backend, make_embedder
    from m2hri_edge.config import ConfigError, load_config
    from m2hri_edge.coordination.addressee_model import load_addressee_model
    from m2hri_edge.evaluation.coordination import (
        STANDARD_FILES,
        featurize_all,
        load_sets,
        make_coordinator,
        stderr_progress,
    )

    if args.limit is not None and args.limit < 1:
        return _fail(f"--limit must be at least 1, got {args.limit}")
    if args.no_refit and args.fit:
        return _fail("--fit refits the weights; --no-refit fits nothing: give one of them")
    try:
        cfg = load_config(args.config)
        paths, skipped = choose_inputs(
            args.data,
            {k: getattr(args, k) for k in STANDARD_FILES},
            STANDARD_FILES,
            {dest: option for option, dest, _ in _COORDINATION_FILES},
        )
        cases = load_sets(paths, limit=args.limit)
        weights = _weights_to_score(args, cfg)
    except (ConfigError, DataFileError) as exc:
        return _fail(str(exc))
    for note in skipped:
        print(f"skipped {note}", file=sys.stderr)
    start = time.perf_counter()
    chat = make_chat_backend(cfg.llm) if args.llm else None
    setting = cfg.coordinator.addressee_model if args.addressee_model is None else args.addressee_model
    embedder = make_embedder(cfg.embed)
    try:
        addressee = load_addressee_model(setting, trunk_of=embedder)
        if addressee is not None:
            addressee.capacity = 200_000  # every line of the dev sets stays cached
    except BackendError as exc:
        return _fail(str(exc))
    coordinator = make_coordinator(embedder, chat=chat, addressee=addressee)
    print(
        f"{len(cases)} turns from {', '.join(map(str, paths.values()))} (limit {args.limit or 'none'}"
        f"{', with the chat model' if chat else ''}; addressee model {setting or 'none'})",
        file=sys.stderr,
    )
    items = featurize_all(coordinator, cases, chat=chat, progress=stderr_progress)
    figures = {
        "turns": len(items),
        "embedder": cfg.embed.model,
        "addressee_model": setting,
        "limit": args.limit,
        "inputs": {k: str(v) for k, v in paths.items()},
        "skipped": skipped,
    }
    if not args.no_refit:
        figures |= _refit(args, cfg, items, coordinator, embedder, addressee, cases, paths)
    if weights is not None:
        figures["given_weights"] = _score_weights(items, coordinator, *weights)
        if args.no_refit:
            figures["side_by_side"] = _side_by_side_fixed(cfg, items, coordinator, figures["given_weights"])
            latency = _latency(embedder, addressee, weights[1], cases, args.latency_turns)
            if latency:
                figures["given_weights"]["decide_latency_two_robots"] = latency
                print(f"  decide latency, two robots, {weights[0]}: {latency}", file=sys.stderr)
    figures["seconds"] = round(time.perf_counter() - start, 1)
    print_json(figures, args.json)
    return 0


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _weights_to_score(args: argparse.Namespace, cfg: AppConfig) -> tuple[str, ScoreModel] | None:
    """(file, ScoreModel) to score as it is: --weights, or with --no-refit alone the config's weights_file."""
    from m2hri_edge.config import resolve_path
    from m2hri_edge.coordination.scoring import ScoreModel

    if args.weights is None and not args.no_refit:
        return None
    path = args.weights if args.weights is not None else resolve_path(cfg, str(cfg.coordinator.weights_file))
    try:
        return str(path), ScoreModel.load(path)
    except ValueError as exc:
        raise DataFileError(
            f"--weights: {exc}" if args.weights is not None else f"weights_file: {exc}"
        ) from None


def _score_weights(items: list[Item], coordinator: Coordinator, file: str, model: ScoreModel) -> dict:
    """The weights decide every turn as they are (nothing fitted): the full report, its headline and the
    check that the combination is not worse than its best single feature on each set."""
    from m2hri_edge.evaluation.addressee import outcome_counts, single_feature_check
    from m2hri_edge.evaluation.coordination import cross_validate, report

    pred = cross_validate(items, coordinator, fixed=model)
    figures = report(items, pred)
    section = {
        "file": file,
        "refit": False,
        "tau": model.tau,
        "uses_addressee_model": model.uses_addressee,
        "headline": _headline(figures),
        "single_feature_check": single_feature_check(items, pred),
        "outcomes": outcome_counts(items, pred),
        **figures,
    }
    if model.uses_addressee and coordinator.addressee is None:
        print(
            f"warning: {file} weighs the addressee model's features, but none is loaded "
            "(--addressee-model ''): they read 0",
            file=sys.stderr,
        )
    print(f"  given weights {file} (as they are, no refit): {section['headline']}", file=sys.stderr)
    return section


def _side_by_side_fixed(cfg: AppConfig, items: list[Item], coordinator: Coordinator, given: dict) -> dict:
    """--no-refit: the trained model alone, the given weights and the config's weights file, nothing
    fitted."""
    from m2hri_edge.config import resolve_path
    from m2hri_edge.coordination.scoring import ScoreModel
    from m2hri_edge.evaluation.addressee import model_alone

    shipped_file = resolve_path(cfg, str(cfg.coordinator.weights_file))
    out: dict = {
        "model_alone": model_alone(items) if coordinator.addressee is not None else {},
        "given": {"file": given["file"], **given["headline"]},
    }
    if Path(given["file"]).resolve() != shipped_file.resolve():
        shipped = ScoreModel.load(shipped_file)
        print(f"  also scoring the config's weights file {shipped_file}", file=sys.stderr)
        out["shipped"] = {
            "file": str(shipped_file),
            **_score_weights(items, coordinator, str(shipped_file), shipped)["headline"],
        }
    check = given["single_feature_check"]
    out["check"] = {task: check[task] for task in ("two_way", "irc", "hospital") if task in check}
    for name in ("model_alone", "given", "shipped"):
        if name in out:
            print(f"  {name}: {out[name]}", file=sys.stderr)
    for task, c in out["check"].items():
        if task == "hospital":
            line = (
                f"silence F1 {c['combination_silence_f1']:.4f} vs {c['best_single_silence_f1']:.4f} "
                f"({c['best_single_feature']})"
            )
        else:
            line = (
                f"top score {c['combination_top_score']:.4f} vs {c['best_single']:.4f} "
                f"({c['best_single_feature']})"
            )
        verdict = "ok" if c["ok"] else "WORSE than its best single feature"
        print(f"  check combination >= best single feature, {task}: {line}: {verdict}", file=sys.stderr)
    return out


def _refit(args, cfg, items, coordinator, embedder, addressee, cases, paths) -> dict:
    """The out-of-fold figures (refitted per fold), the --fit weights file, and the side-by-side sections."""
    from m2hri_edge.evaluation.coordination import BALANCE_GRID, cross_validate, report, stderr_progress

    grid = (0.5,) if args.balance == "equal" else BALANCE_GRID
    pred = cross_validate(items, coordinator, priors=_PRIORS, progress=stderr_progress, grid=grid)
    figures = {"folds": "5, by dialogue / conversation (two-way: contiguous blocks)", **report(items, pred)}
    if args.fit:
        figures["fitted"] = _fit_and_save(args, cfg, items, figures, grid, addressee, paths)
    figures["issue28"] = _side_by_side(args, cfg, items, coordinator, pred, embedder, addressee, cases, grid)
    return figures


def _fit_and_save(args, cfg, items, figures, grid, addressee, paths) -> dict:
    from m2hri_edge.evaluation.coordination import fit

    model = fit(items, priors=_PRIORS, grid=grid)
    hospital = figures.get("hospital", {}).get("coordinator", {})
    two_way = figures.get("two_way", {}).get("coordinator", {})
    implicit = figures.get("irc", {}).get("implicit", {})
    model = replace(
        model,
        provenance={
            **model.provenance,
            "fitted_by": "m2hri eval coordination --fit"
            + (" --llm" if args.llm else "")
            + (f" --limit {args.limit}" if args.limit else ""),
            "data": " + ".join(f"{task}: {Path(path).name}" for task, path in paths.items()),
            "turns": len(items),
            "embedder": cfg.embed.model,
            "addressee_model": (
                cfg.coordinator.addressee_model if args.addressee_model is None else args.addressee_model
            )
            or "none",
            "addressee_model_sha256": hashlib.sha256(addressee.adapter.read_bytes()).hexdigest()
            if addressee
            else "",
            "tau_rule": "best silence F1 on the hospital turns among the taus answering >= 90% of those "
            "addressed",
            "cv_two_way_right_only": round(two_way.get("right_only", 0.0), 4),
            "cv_irc_implicit_right_only": round(implicit.get("right_only", 0.0), 4),
            "cv_hospital_answer_recall": round(hospital.get("answer_recall", 0.0), 4),
            "cv_hospital_silence_precision": round(hospital.get("silence_precision", 0.0), 4),
            "priors": ", ".join(f"{k}={v}" for k, v in _PRIORS.items())
            + " (not in the dev data; set by hand)",
        },
    )
    model.save(
        args.out,
        header="Coordinator calibration. Regenerate with the command in [provenance].fitted_by\n"
        "and --data pointing at eval/coordination.",
    )
    print(f"wrote {args.out}", file=sys.stderr)
    return {
        "tau": model.tau,
        "respond_bias": round(model.respond_bias, 3),
        "respond_weights": {k: round(v, 3) for k, v in model.respond.items()},
        "address_weights": {k: round(v, 3) for k, v in model.address.items()},
    }


def _headline(rep: dict) -> dict[str, float]:
    """The issue's three targets and the hospital figures, from one report()."""
    out = {}
    if "two_way" in rep:
        out["two_way_right_only"] = round(rep["two_way"]["coordinator"]["right_only"], 4)
    if "irc" in rep:
        out["irc_implicit_right_only"] = round(rep["irc"]["implicit"]["right_only"], 4)
        out["irc_named_right_only"] = round(rep["irc"]["explicit"]["right_only"], 4)
    if "hospital" in rep:
        h = rep["hospital"]["coordinator"]
        out |= {k: round(h[k], 4) for k in ("answer_recall", "silence_precision", "silence_f1")}
    overlap = [rep[t]["coordinator"]["overlap"] for t in ("two_way", "irc") if t in rep]
    out["overlap_max"] = round(max(overlap, default=0.0), 4)
    return out


def _side_by_side(args, cfg, items, coordinator, pred, embedder, addressee, cases, grid) -> dict:
    """The trained model alone, the coordinator with it and without it (both refitted out of fold), and
    the shipped weights file as it is; the single-feature check; outcome counts; decide() latency."""
    from m2hri_edge.config import resolve_path
    from m2hri_edge.coordination.scoring import MODEL_FEATURES, ScoreModel
    from m2hri_edge.evaluation.addressee import model_alone, outcome_counts, single_feature_check
    from m2hri_edge.evaluation.coordination import cross_validate, report

    out: dict = {"with_model_out_of_fold": _headline(report(items, pred))}
    old = cross_validate(items, coordinator, priors=_PRIORS, drop=MODEL_FEATURES, grid=grid)
    out["old_coordinator_out_of_fold"] = _headline(report(items, old))
    # with --fit, the file just written (fitted on all of these turns: in sample)
    weights = args.out if args.fit else str(cfg.coordinator.weights_file)
    shipped = ScoreModel.load(args.out if args.fit else resolve_path(cfg, weights))
    out["shipped_weights"] = {
        "file": str(weights),
        "in_sample": bool(args.fit),
        "uses_addressee_model": shipped.uses_addressee,
        **_headline(report(items, cross_validate(items, coordinator, fixed=shipped))),
    }
    if addressee is not None:
        out["model_alone"] = model_alone(items)
    out["single_feature_check"] = single_feature_check(items, pred)
    out["outcomes"] = outcome_counts(items, pred)
    latency = _latency(embedder, addressee, shipped, cases, args.latency_turns)
    if latency:
        out["decide_latency_two_robots"] = latency
    for name, section in out.items():
        print(f"  {name}: {section}", file=sys.stderr)
    return out


def _latency(embedder, addressee, model: ScoreModel, cases, turns: int) -> dict:
    """decide() on the first ``turns`` two-way turns with ``model``, each encoder fresh (see decide_latency);
    {} when there are none to time."""
    from m2hri_edge.coordination.addressee_model import AddresseeModel
    from m2hri_edge.coordination.scoring import SimilarityCache
    from m2hri_edge.evaluation.addressee import decide_latency
    from m2hri_edge.evaluation.coordination import make_coordinator

    two_way = [c for c in cases if c.task == "two_way"]
    if not two_way or turns <= 0:
        return {}

    def fresh():
        trained = (AddresseeModel(addressee.base, addressee.adapter, trunk_of=embedder)
                   if addressee is not None else None)
        if trained is not None:
            trained.scores("warm up", {"a": ["load the encoder"]})
        return make_coordinator(SimilarityCache(embedder), model=model, addressee=trained)

    return decide_latency(fresh, two_way, turns)
