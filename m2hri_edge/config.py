"""Typed configuration loaded from ``configs/*.toml`` and validated at the edge.

Every section is a frozen dataclass. :func:`load_config` converts the TOML tables into them with one
generic converter that checks types, bounds (``field(metadata=bounds(...))``) and choices, and
rejects unknown keys. A bad value raises :class:`ConfigError` naming the file, the dotted key and
what is allowed. A config never names a Python import path: backends are chosen by short names.
The sections nao_client reads too (``[twin]``, ``[bridge]``), the converter and the checks they share
are in :mod:`m2hri_wire.settings`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from m2hri_wire.settings import (
    BridgeConfig,
    TwinConfig,
    bounds,
    check_bridge,
    check_robot_ids,
    check_room,
    read_toml,
    replace_sections,
)
from m2hri_wire.settings import ConfigError as ConfigError  # importers name it here
from m2hri_wire.settings import build_section as build_section

TRAITS = ("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism")


@dataclass(frozen=True)
class Personality:
    """Big Five vector B = (O, C, E, A, N): integers 1..5, 3 is neutral; every trait is required."""

    openness: int = field(metadata=bounds(1, 5))
    conscientiousness: int = field(metadata=bounds(1, 5))
    extraversion: int = field(metadata=bounds(1, 5))
    agreeableness: int = field(metadata=bounds(1, 5))
    neuroticism: int = field(metadata=bounds(1, 5))

    def as_dict(self) -> dict[str, int]:
        return {t: getattr(self, t) for t in TRAITS}


@dataclass(frozen=True)
class AgentConfig:
    """One robot agent: its identity and where its robot is."""

    name: str = field(metadata=bounds(min_len=1))
    personality: Personality
    robot_id: str = field(metadata=bounds(min_len=1))
    address: str = ""
    voice: str = "default"
    # pose in the room: x_m, y_m, theta_rad (the twin places the robot there)
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    aliases: tuple[str, ...] = ()


@dataclass(frozen=True)
class SessionConfig:
    """How a conversation runs."""

    coordination: Literal["calibrated", "none"] = "calibrated"
    working_memory_turns: int = field(default=8, metadata=bounds(1, 64))
    max_consecutive_robot_turns: int = field(default=3, metadata=bounds(1, 20))
    user_id: str = field(default="participant", metadata=bounds(min_len=1))
    runs_dir: str = "runs"
    max_input_chars: int = field(default=2000, metadata=bounds(16, 100_000))
    # the robot that takes the turn nods (or, if extraverted, says a short filler) while it plans
    turn_cue: bool = True
    # recall runs beside the coordinator instead of before it
    concurrent_recall: bool = True


@dataclass(frozen=True)
class LLMConfig:
    """The one chat model shared by all agents and the coordinator."""

    backend: Literal["llama_cpp", "replay", "openai_http"] = "llama_cpp"
    # a name from models/manifest.toml, or a path to a GGUF file
    model: str = "qwen2.5-coder-0.5b-instruct-q4_k_m"
    n_ctx: int = field(default=2048, metadata=bounds(256, 131072))
    n_threads: int = field(default=2, metadata=bounds(1, 256))
    n_batch: int = field(default=256, metadata=bounds(8, 8192))
    max_tokens: int = field(default=160, metadata=bounds(8, 4096))
    temperature: float = field(default=0.0, metadata=bounds(0.0, 2.0))
    seed: int = 0
    timeout_s: float = field(default=60.0, metadata=bounds(0.1, 3600))
    # llama_cpp only: RAM for saved KV states, so each agent's stable prompt prefix is reused
    # across turns even when other agents and the coordinator ran in between (0 = off)
    prompt_cache_mb: int = field(default=256, metadata=bounds(0, 65536))
    # llama_cpp only: a folder where each agent's evaluated system prompt is kept (backends/kv_states.py),
    # so the next start-up reads it instead of evaluating it again ("" = off; needs prompt_cache_mb > 0)
    kv_state_dir: str = ""
    # llama_cpp only: greedy replies under the schema ask the grammar about the best token first and
    # filter the whole vocabulary only when it is rejected (backends/llama_sampling.py, CheckedGreedy);
    # the same tokens as llama.cpp's own sampler, without filtering the whole vocabulary at every step
    checked_greedy: bool = True
    # openai_http only: base URL of an OpenAI-compatible server (docs/SHARED-SERVER.md)
    url: str = ""
    # openai_http only: resends after a refused connection or a 5xx, with doubling backoff from 0.5 s
    http_retries: int = field(default=2, metadata=bounds(0, 10))
    # openai_http only: the environment variable holding the server's API key ("" = no key sent);
    # the key itself never goes in a config file
    api_key_env: str = ""
    # openai_http only: how a JSON schema is sent; "auto" tries OpenAI's json_schema, then the
    # json_object + schema form of llama-cpp-python's server
    schema_format: Literal["auto", "json_schema", "json_object"] = "auto"
    # replay only: a JSONL file of canned replies
    replay_file: str = ""


@dataclass(frozen=True)
class EmbedConfig:
    """Sentence embeddings for coordination features and memory.

    ``numpy`` computes the same all-MiniLM-L6-v2 vectors as ``sentence_transformers`` without importing
    torch (an embedding process peaks at 0.21 GB instead of 0.55-0.93 GB); a memory store built by either
    opens with the other.
    """

    backend: Literal["sentence_transformers", "numpy", "hash"] = "numpy"
    model: str = "all-minilm-l6-v2"
    # what runs the numpy backend's layers: onnxruntime gives the same vectors, about 1.7x faster for a
    # live query's few tokens (the [onnx] extra; docs/BENCHMARKS.md, Embeddings)
    runtime: Literal["numpy", "onnxruntime"] = "numpy"


@dataclass(frozen=True)
class CoordinatorConfig:
    """Who answers each turn."""

    tau: float = field(default=0.5, metadata=bounds(0.0, 1.0))
    top_k: int = field(default=2, metadata=bounds(1, 16))
    name_match_threshold: float = field(default=0.78, metadata=bounds(0.5, 1.0))
    use_llm: bool = True
    max_tokens: int = field(default=2, metadata=bounds(1, 16))
    # calibration weights fitted on the dev data (m2hri eval coordination --fit); see docs
    weights_file: str = "configs/coordinator_weights.toml"
    # share of the user's turns meant for the robots in this setting (0: as in the fitting data, the
    # hospital dialogues, where two people also talk to each other); shifts the respond prior
    addressed_share: float = field(default=0.0, metadata=bounds(0.0, 0.999))
    # the trained addressee model (a manifest name or a path to its file; "" = none): the weights file's
    # "addressee" features read it
    addressee_model: str = "addressee-minilm"
    # outcomes beyond answer / silent: "wait" when the runner-up's score is at least wait_ratio of the best
    # one's, "unclear" when the best score is within unclear_margin below tau, "to_group" for several robots
    # (the session acts on them: coordination/outcomes.py)
    outcomes: bool = False
    wait_ratio: float = field(default=0.6, metadata=bounds(0.0, 1.0))
    unclear_margin: float = field(default=0.1, metadata=bounds(0.0, 1.0))


@dataclass(frozen=True)
class PlannerConfig:
    """The per-agent action planner."""

    retries: int = field(default=1, metadata=bounds(0, 5))
    max_actions: int = field(default=4, metadata=bounds(1, 12))
    max_speech_chars: int = field(default=240, metadata=bounds(16, 2000))
    regenerate_out_of_character: int = field(default=1, metadata=bounds(0, 5))
    # a reply regenerated because it echoed or broke character is sampled at this temperature: greedy
    # decoding of nearly the same prompt writes nearly the same reply again
    retry_temperature: float = field(default=0.7, metadata=bounds(0.0, 2.0))
    # hand each action to the twin and the robot as soon as the model has written it
    stream: bool = True
    # evaluate each agent's next prompt prefix (system prompt + conversation) between turns
    prewarm: bool = True
    # streamed replies open with speech; a backend that can continue a given opening (llama.cpp)
    # evaluates '{"actions": [{"do": "speak", "text": "' with the prompt instead of generating it
    speech_first: bool = True
    # the personality's style rules again at the start of each turn's message (before the conversation,
    # so it is pre-evaluated with it): from the system prompt alone a small model drifts to its
    # assistant voice
    persona_reminder: bool = True
    # the system prompt's worked example answers in the robot's own voice (personality.voiced_reply)
    # instead of one warm greeting for every robot
    voiced_example: bool = False
    # persona guidance: each streamed reply is decoded against the same model's reading of it under the
    # opposite personality's prompt (backends.llama_sampling.Guidance), log p + g x (log p - log q); 0 is off.
    # It costs a second context on the same weights and a second decode step per token
    persona_guidance: float = field(default=0.0, metadata=bounds(0.0, 5.0))
    # a reply to a question about the user that uses nothing recalled about them is planned once more,
    # with what the memories say named at the end of the prompt (Planner.memory_keys)
    memory_check: bool = True
    # the reply must use (and the second try names) the statements nearest the question: those within
    # this cosine margin of the nearest, when that one is at least the floor (else any of them counts)
    memory_focus_margin: float = field(default=0.05, metadata=bounds(0.0, 2.0))
    memory_focus_floor: float = field(default=0.15, metadata=bounds(-1.0, 1.0))
    # how recalled memories about the present user read in the prompt: "second", as the robot would say
    # them to the user ("Your dog is called Pepper."), or "third", naming the user ("Ruth's dog ...")
    memory_person: Literal["second", "third"] = "second"
    # an answer from memory to a question about the user alone begins with "You" (speech-first backends)
    answer_lead: bool = True
    # ... and with the one recalled fact it is about, said to the user ("Your sister's name is Klara."),
    # when the recall is unambiguous; the model adds its own words after it
    fact_lead: bool = True


@dataclass(frozen=True)
class MemoryConfig:
    """Long-term memory (semantic and episodic stores per agent)."""

    long_term: bool = False
    data_dir: str = "data/memory"
    top_k: int = field(default=5, metadata=bounds(1, 50))
    weight_relevance: float = field(default=1.0, metadata=bounds(0.0, 10.0))
    weight_recency: float = field(default=0.2, metadata=bounds(0.0, 10.0))
    weight_importance: float = field(default=0.2, metadata=bounds(0.0, 10.0))
    recency_half_life_h: float = field(default=72.0, metadata=bounds(0.01, 1e6))
    dedup_similarity: float = field(default=0.92, metadata=bounds(0.0, 1.0))
    index: Literal["auto", "flat", "hnsw", "ivf"] = "auto"
    shared_scope: bool = False
    # "auto" switches a user's dense index from flat to HNSW at this many entries
    index_switch_at: int = field(default=50_000, metadata=bounds(16, 100_000_000))
    hnsw_ef_search: int = field(default=96, metadata=bounds(8, 4096))
    ivf_nprobe: int = field(default=24, metadata=bounds(1, 4096))
    # reciprocal rank fusion: score += weight / (rrf_k + rank) per signal; defaults chosen on the
    # LoCoMo dev data (docs/BENCHMARKS.md, Memory), where BM25 is the stronger signal
    rrf_k: float = field(default=10.0, metadata=bounds(1.0, 1000.0))
    weight_dense: float = field(default=0.7, metadata=bounds(0.0, 10.0))
    weight_lexical: float = field(default=1.0, metadata=bounds(0.0, 10.0))
    # candidates each signal contributes before fusion
    candidates: int = field(default=50, metadata=bounds(1, 10_000))
    # weight of the kind affinity (memory.kinds) when the user asks about themselves: recall ranks
    # 3 x top_k candidates again with it, and the planner's memory check measures relevance with it;
    # 0 turns both off; 0.3 keeps the wanted statement while the focus keeps about one
    # (docs/history/BENCHMARKS-journal.md, "Removed experiments")
    kind_weight: float = field(default=0.3, metadata=bounds(0.0, 10.0))
    # controller: below this similarity a candidate fact is added without asking the model
    related_similarity: float = field(default=0.6, metadata=bounds(0.0, 1.0))
    controller_max_tokens: int = field(default=200, metadata=bounds(16, 2048))
    # bound on turns waiting for the background writer; remember() drops (and logs) beyond it
    queue_size: int = field(default=64, metadata=bounds(1, 100_000))
    # fsync the journal on every write (survives power loss); off only for bulk ingest benchmarks
    fsync: bool = True
    snapshot_every: int = field(default=2000, metadata=bounds(1, 10_000_000))


@dataclass(frozen=True)
class ExecutionConfig:
    """Where validated policies go."""

    executor: Literal["recording", "twin", "bridge"] = "recording"


@dataclass(frozen=True)
class PerceptionConfig:
    """Speech and camera perception (see m2hri_edge/perception)."""

    # a name from models/manifest.toml, or a path to a CTranslate2 Whisper folder
    asr_model: str = "whisper-tiny-en"
    camera: Literal["none", "twin", "webcam", "file"] = "none"
    vision: Literal["cues", "vlm", "none"] = "cues"
    # a manifest name or a folder saved by transformers' save_pretrained (vision = "vlm" only)
    vlm_model: str = ""
    vlm_max_new_tokens: int = field(default=32, metadata=bounds(1, 512))
    vlm_prompt: str = "Describe the person in front of you and what they are doing, in one sentence."
    asr_threads: int = field(default=2, metadata=bounds(1, 64))
    asr_beam_size: int = field(default=1, metadata=bounds(1, 10))
    asr_language: str = "en"
    # a segment is dropped when Whisper thinks it is not speech or is unsure of its words
    asr_no_speech_max: float = field(default=0.6, metadata=bounds(0.0, 1.0))
    asr_logprob_min: float = field(default=-1.0, metadata=bounds(-10.0, 0.0))
    asr_compression_max: float = field(default=2.4, metadata=bounds(1.0, 10.0))
    # bias recognition towards the robots' names and the enrolled users' names
    asr_hotwords: bool = True
    # microphone end-of-utterance detection
    mic_device: str = ""
    end_silence_ms: int = field(default=600, metadata=bounds(100, 5000))
    min_speech_ms: int = field(default=250, metadata=bounds(20, 5000))
    max_utterance_s: float = field(default=20.0, metadata=bounds(1.0, 120.0))
    vad_margin_db: float = field(default=12.0, metadata=bounds(1.0, 60.0))
    # barge-in: user speech this long while a robot talks stops the robot
    barge_in: bool = True
    barge_in_ms: int = field(default=200, metadata=bounds(40, 3000))
    # camera cues
    min_face_px: int = field(default=20, metadata=bounds(8, 1000))
    # enrolled users: names the identity tracker maps spoken introductions onto
    users: tuple[str, ...] = ()


@dataclass(frozen=True)
class AppConfig:
    """The whole configuration of one session."""

    agents: tuple[AgentConfig, ...] = field(metadata=bounds(min_len=1))
    session: SessionConfig = field(default_factory=SessionConfig)
    llm: LLMConfig = field(default_factory=LLMConfig)
    embed: EmbedConfig = field(default_factory=EmbedConfig)
    coordinator: CoordinatorConfig = field(default_factory=CoordinatorConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    twin: TwinConfig = field(default_factory=TwinConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    # where the file was read from (not a TOML key)
    source: str = field(default="<memory>", metadata={"internal": True})

    def agent(self, name: str) -> AgentConfig:
        for a in self.agents:
            if a.name == name:
                return a
        raise KeyError(f"unknown agent {name!r}; agents are {', '.join(a.name for a in self.agents)}")

    def with_overrides(self, **sections: Any) -> AppConfig:
        """A copy with whole sections or fields replaced: ``with_overrides(memory={"long_term": True})``."""
        return replace_sections(self, **sections)


def config_from_dict(data: dict[str, Any], source: str = "<memory>") -> AppConfig:
    """Validates a parsed TOML document. Errors start with ``source``."""
    try:
        cfg = build_section(AppConfig, data, "")
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    names = [a.name.casefold() for a in cfg.agents]
    if len(set(names)) != len(names):
        raise ConfigError(f"{source}: agents: names must be unique, got {[a.name for a in cfg.agents]}")
    if cfg.llm.backend == "openai_http" and not cfg.llm.url.startswith(("http://", "https://")):
        raise ConfigError(
            f"{source}: llm.url: llm.backend = 'openai_http' needs the server's http:// or https:// URL, "
            f"got {cfg.llm.url!r}"
        )
    problem = (
        check_robot_ids([a.robot_id for a in cfg.agents])
        or check_room(cfg.twin, [a.pose for a in cfg.agents])
        or _check_twin(cfg)
        or check_bridge(
            cfg.bridge, spawns_client=cfg.execution.executor == "bridge" and cfg.bridge.spawn_client
        )
    )
    if problem:
        raise ConfigError(f"{source}: {problem}")
    return dataclasses.replace(cfg, source=source)


def _check_twin(cfg: AppConfig) -> str | None:
    from twin.library import check_posture

    problem = check_posture(cfg.twin.initial_posture)
    if problem:
        return problem
    if cfg.perception.camera == "twin" and not cfg.twin.enabled:
        return 'perception.camera: "twin" needs twin.enabled = true (the twin renders the head cameras)'
    return None


def resolve_path(cfg: AppConfig, value: str) -> Path:
    """A path from config: absolute, relative to the working directory, or to the repository."""
    p = Path(value)
    if p.is_absolute() or p.exists():
        return p
    repo = Path(__file__).resolve().parents[1]
    return repo / p


def load_config(path: str | Path, overrides: dict[str, dict[str, Any]] | None = None) -> AppConfig:
    """Reads and validates a TOML config file; ``overrides`` (section -> {key: value}) are merged first."""
    data, source = read_toml(path, overrides)
    return config_from_dict(data, source)
