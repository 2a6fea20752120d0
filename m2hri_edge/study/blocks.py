"""The study's blocks: scenario definitions under ``scenarios/study/`` expanded into user-script variations.

A block file holds the script as templates (a list of alternative phrasings per turn, ``{key}``
placeholders filled from ``pools``); :meth:`Block.variations` expands it into concrete, numbered
variations, deterministically from a seed, so a sample of runs is a sample of scripts and not one anecdote.
Each variation carries what the measures expect (the high-trait robot, the preferences to recall, the
addressed robot), so measuring needs the run folder only and never the configuration.
"""

from __future__ import annotations

import random
import string
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from m2hri_edge.config import TRAITS

BLOCKS_DIR = Path(__file__).resolve().parents[2] / "scenarios" / "study"
PERSONALITY_BLOCKS = ("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism")
BLOCK_NAMES = (*PERSONALITY_BLOCKS, "control", "memory", "coordination")
Kind = Literal["personality", "memory", "coordination"]
HIGH, LOW, NEUTRAL = 5, 1, 3


class BlockError(ValueError):
    """A block name or block file is wrong; the message names the file, the key and what is allowed."""


@dataclass(frozen=True)
class StudyTurn:
    """One scripted user line and what should follow it.

    Attributes:
        say: the user's words.
        addressed: robots named in it (None: an implicit turn that names nobody).
        recall: for memory questions, the accepted forms of the preference the answer should use.
    """

    say: str
    addressed: tuple[str, ...] | None = None
    recall: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"say": self.say, "addressed": list(self.addressed) if self.addressed is not None else None,
                "recall": list(self.recall)}


@dataclass(frozen=True)
class Variation:
    """One concrete user script of a block, with the personalities it runs with and what it expects."""

    block: str
    kind: Kind
    index: int
    seed: int
    user_id: str
    sessions: tuple[tuple[StudyTurn, ...], ...]
    # agent name -> Big Five levels; empty: the config's personalities (memory and coordination blocks)
    personalities: Mapping[str, Mapping[str, int]] = field(default_factory=dict)
    expected: Mapping[str, Any] = field(default_factory=dict)

    @property
    def id(self) -> str:
        return f"s{self.seed}-v{self.index:03d}"

    def truncated(self, max_turns: int | None) -> Variation:
        """The same variation with each session cut to its first ``max_turns`` turns (smoke runs)."""
        if max_turns is None:
            return self
        sessions = tuple(s[:max_turns] for s in self.sessions)
        expected = dict(self.expected)
        if self.kind == "memory":
            # only the preferences stated in the kept turns of session 1 can be asked about in session 2
            stated = {tuple(p["forms"]) for p in expected["preferences"][:max_turns]}
            asked = tuple(t for t in self.sessions[1] if t.recall in stated)
            sessions = (sessions[0], asked)
            expected["preferences"] = expected["preferences"][:max_turns]
        return Variation(self.block, self.kind, self.index, self.seed, self.user_id, sessions,
                         self.personalities, expected)

    def to_dict(self) -> dict[str, Any]:
        return {"block": self.block, "kind": self.kind, "index": self.index, "seed": self.seed, "id": self.id,
                "user_id": self.user_id, "sessions": [[t.to_dict() for t in s] for s in self.sessions],
                "personalities": {k: dict(v) for k, v in self.personalities.items()},
                "expected": dict(self.expected)}


@dataclass(frozen=True)
class Block:
    """A study block read from its YAML file; see docs/STUDY.md for the format."""

    name: str
    kind: Kind
    description: str
    conditions: Mapping[str, Mapping[str, Mapping[str, Any]]]
    spec: Mapping[str, Any]
    path: Path

    @property
    def trait(self) -> str | None:
        """The contrasted trait of a personality block (None for the control block and other kinds)."""
        return self.spec.get("trait")

    def variations(self, n: int, seed: int = 0, agents: Sequence[str] = ("Nova", "Orion")) -> list[Variation]:
        """The first ``n`` variations for ``seed``; the same arguments always give the same scripts."""
        if len(agents) != 2:
            raise BlockError(
                f"{self.path}: the study blocks need exactly two robots, the config has {list(agents)}"
            )
        return [self._variation(i, seed, (agents[0], agents[1])) for i in range(n)]

    def _variation(self, index: int, seed: int, agents: tuple[str, str]) -> Variation:
        # a string seed hashes deterministically (random.seed version 2), unlike hash() of a tuple
        rng = random.Random(f"{self.name}|{seed}|{index}")
        values = {key: rng.choice(pool) for key, pool in self.spec["pools"].items()}
        if self.kind == "personality":
            return self._personality(index, seed, agents, rng, values)
        if self.kind == "memory":
            return self._memory(index, seed, rng, values)
        return self._coordination(index, seed, agents, rng, values)

    def _personality(self, index: int, seed: int, agents: tuple[str, str], rng: random.Random,
                     values: dict[str, str]) -> Variation:
        # counterbalanced: the high robot alternates with the
        # variation, so a judge cannot win by name or order
        high, low = (agents[0], agents[1]) if index % 2 == 0 else (agents[1], agents[0])
        fill = {**values, "a": agents[0], "b": agents[1]}
        turns = tuple(StudyTurn(_fill(rng.choice(alts), fill, self.path), tuple(agents))
                      for alts in self.spec["turns"])
        trait = self.trait
        levels = {high: {t: NEUTRAL for t in TRAITS}, low: {t: NEUTRAL for t in TRAITS}}
        if trait is not None:
            levels[high][trait], levels[low][trait] = HIGH, LOW
        # the control block has no high robot; its nominal label alternates the same way, so chance is 50%
        expected = {"trait": trait, "high": high, "low": low, "control": trait is None}
        return Variation(
            self.name, "personality", index, seed, values["name"].lower(), (turns,), levels, expected
        )

    def _memory(self, index: int, seed: int, rng: random.Random, values: dict[str, str]) -> Variation:
        cats = self.spec["categories"]
        required = list(self.spec["required"])
        others = [c for c in cats if c not in required]
        chosen = required + rng.sample(others, int(self.spec.get("extra", 0)))
        stated, asked, prefs = [], [], []
        for cat in chosen:
            forms = rng.choice(cats[cat]["values"])
            value = forms[0]
            line = _fill(
                rng.choice(cats[cat]["state"]),
                {"value": value, "Value": value[:1].upper() + value[1:]},
                self.path,
            )
            stated.append(line)
            asked.append(StudyTurn(rng.choice(cats[cat]["ask"]), recall=tuple(forms)))
            prefs.append({"category": cat, "value": value, "forms": list(forms)})
        name = values["name"]
        stated[0] = f"Hi, I'm {name}. {stated[0]}"
        rng.shuffle(asked)
        session1 = tuple(StudyTurn(s) for s in stated)
        return Variation(self.name, "memory", index, seed, name.lower(), (session1, tuple(asked)),
                         expected={"preferences": prefs})

    def _coordination(self, index: int, seed: int, agents: tuple[str, str], rng: random.Random,
                      values: dict[str, str]) -> Variation:
        turns = []
        for entry in self.spec["turns"]:
            fill = dict(values)
            addressed: tuple[str, ...] | None = None
            if entry["address"] == "named":
                robot = rng.choice(agents)
                fill |= {"robot": robot, "other": agents[1] if robot == agents[0] else agents[0]}
                addressed = (robot,)
            turns.append(StudyTurn(_fill(rng.choice(entry["say"]), fill, self.path), addressed))
        return Variation(self.name, "coordination", index, seed, values["name"].lower(), (tuple(turns),))


def _fill(template: str, values: Mapping[str, str], path: Path) -> str:
    missing = [f for _, f, _, _ in string.Formatter().parse(template) if f and f not in values]
    if missing:
        raise BlockError(f"{path}: template {template!r} uses {{{missing[0]}}}, which no pool defines; "
                         f"defined: {', '.join(sorted(values))}")
    return template.format(**values)


# -- loading ------------------------------------------------------------------------------------------------

_KINDS = ("personality", "memory", "coordination")


def load_block(name: str, directory: Path = BLOCKS_DIR) -> Block:
    """Reads block ``name`` from ``directory``, or the block file ``name`` names (a path ending in
    .yaml or .yml: a block of one's own, or a copy of ours with another condition); an unknown name
    lists the valid ones."""
    if name.endswith((".yaml", ".yml")):
        path = Path(name)
        if not path.is_file():
            raise BlockError(f"no block file {path}")
        name = path.stem
    else:
        path = directory / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in directory.glob("*.yaml")) if directory.is_dir() else []
        raise BlockError(
            f"unknown block {name!r}; valid blocks: {', '.join(known) or '(none in ' + str(directory) + ')'}"
        )
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise BlockError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise BlockError(f"{path}: expected a mapping with name, kind and the script")
    kind = data.get("kind")
    if kind not in _KINDS:
        raise BlockError(f"{path}: kind: {kind!r} is not allowed; use one of {', '.join(_KINDS)}")
    _check_spec(path, kind, data)
    conditions = data.get("conditions") or {"default": {}}
    if not isinstance(conditions, dict) or not all(isinstance(v, dict) for v in conditions.values()):
        raise BlockError(
            f"{path}: conditions must map a condition name to config overrides (section -> table)"
        )
    return Block(
        str(data.get("name") or name), kind, str(data.get("description", "")), conditions, data, path
    )


def _check_spec(path: Path, kind: str, data: Mapping[str, Any]) -> None:
    """Checks the keys each kind needs, so a bad file fails on load and not halfway through a run."""
    pools = data.get("pools")
    if (
        not isinstance(pools, dict)
        or not pools.get("name")
        or not all(isinstance(v, list) and v for v in pools.values())
    ):
        raise BlockError(f"{path}: pools: needs a non-empty list per key, including name (the user's names)")
    if kind == "personality":
        trait = data.get("trait")
        if trait is not None and trait not in TRAITS:
            raise BlockError(
                f"{path}: trait: {trait!r} is not a Big Five trait; use one of {', '.join(TRAITS)} or null"
            )
        _check_turns(path, data.get("turns"), lambda t: t)
    elif kind == "memory":
        cats = data.get("categories")
        if not isinstance(cats, dict) or not cats:
            raise BlockError(f"{path}: categories: needs at least one category with values, state and ask")
        for cat, spec in cats.items():
            for key in ("values", "state", "ask"):
                if not isinstance(spec, dict) or not isinstance(spec.get(key), list) or not spec[key]:
                    raise BlockError(f"{path}: categories.{cat}.{key}: needs a non-empty list")
        unknown = [c for c in data.get("required", []) if c not in cats]
        if unknown:
            raise BlockError(
                f"{path}: required: {unknown[0]!r} is not a category; categories: {', '.join(cats)}"
            )
        extra = data.get("extra", 0)
        if not isinstance(extra, int) or extra < 0 or extra > len(cats) - len(data.get("required", [])):
            raise BlockError(f"{path}: extra: {extra!r} must be 0..the number of categories not required")
    else:
        _check_turns(path, data.get("turns"), lambda t: t.get("say") if isinstance(t, dict) else None)
        for i, t in enumerate(data["turns"]):
            if t.get("address") not in ("named", "implicit"):
                raise BlockError(f"{path}: turns[{i}].address: {t.get('address')!r}; use named or implicit")


def _check_turns(path: Path, turns: Any, alternatives: Any) -> None:
    if not isinstance(turns, list) or not turns:
        raise BlockError(f"{path}: turns: needs a non-empty list")
    for i, t in enumerate(turns):
        alts = alternatives(t)
        if not isinstance(alts, list) or not alts or not all(isinstance(a, str) and a for a in alts):
            raise BlockError(f"{path}: turns[{i}]: needs a non-empty list of alternative phrasings")


def load_blocks(names: Sequence[str] = BLOCK_NAMES, directory: Path = BLOCKS_DIR) -> dict[str, Block]:
    """Every named block, loaded and checked."""
    return {n: load_block(n, directory) for n in names}
