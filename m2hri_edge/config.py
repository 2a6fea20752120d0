"""Typed configuration loaded from ``configs/*.toml`` and validated at the edge.

Every section is a frozen dataclass. :func:`load_config` converts the TOML tables into them with one
generic converter that checks types, bounds (``field(metadata=bounds(...))``) and choices, and
rejects unknown keys. A bad value raises :class:`ConfigError` naming the file, the dotted key and
what is allowed. A config never names a Python import path: backends are chosen by short names.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

TRAITS = ("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism")


class ConfigError(ValueError):
    """A configuration value is missing or not allowed. The message names file, key and rule."""


def bounds(
    low: float | None = None, high: float | None = None, *, min_len: int | None = None
) -> dict[str, Any]:
    """Field metadata for numeric bounds (inclusive) or a minimum length."""
    return {"low": low, "high": high, "min_len": min_len}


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
    # filter the whole vocabulary only when it is rejected (backends/llama_cpp.py, CheckedGreedy);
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
    # so it is pre-evaluated with it): from the system prompt alone a small model drifts to its assistant voice
    persona_reminder: bool = True
    # the system prompt's worked example answers in the robot's own voice (personality.voiced_reply)
    # instead of one warm greeting for every robot
    voiced_example: bool = False
    # persona guidance: each streamed reply is decoded against the same model's reading of it under the
    # opposite personality's prompt (backends.llama_cpp.Guidance), log p + g x (log p - log q); 0 is off.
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
    # 0 turns both off; 0.3 keeps the wanted statement while the focus keeps about one (docs/BENCHMARKS.md,
    # Removed experiments)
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
class TwinConfig:
    """The PyBullet digital twin: the room, the user, and whether actions are validated."""

    enabled: bool = True
    room_m: tuple[float, float] = (6.0, 6.0)
    user_pose: tuple[float, float, float] = (1.2, 0.0, 3.14159)
    render: bool = False
    # height of the centre of the user's face (1.2 m: an adult seated on a chair)
    user_face_height_m: float = field(default=1.2, metadata=bounds(0.3, 2.2))
    # robots start with the head turned to the user's face, as NAO's basic awareness does
    gaze_at_user: bool = True
    initial_posture: str = "StandInit"
    # how long the twin's approval of an action stays valid for nao_client
    approval_ttl_s: float = field(default=30.0, metadata=bounds(0.1, 3600.0))


@dataclass(frozen=True)
class ExecutionConfig:
    """Where validated policies go."""

    executor: Literal["recording", "twin", "bridge"] = "recording"


@dataclass(frozen=True)
class BridgeConfig:
    """The ZMQ link to nao_client (both ends read this section; see docs/DEPLOY-NAO-LAB.md)."""

    # where the controller connects; nao_client binds here too unless ``bind`` is set
    endpoint: str = "tcp://127.0.0.1:5757"
    keys_dir: str = "data/keys"
    # plain, unauthenticated ZMQ: only for loopback tests, refused on any other address
    insecure: bool = False
    # per attempt: how long the controller waits for any reply before resending
    timeout_ms: int = field(default=2000, metadata=bounds(10, 600_000))
    retries: int = field(default=3, metadata=bounds(0, 20))
    heartbeat_ms: int = field(default=500, metadata=bounds(10, 60_000))
    # nao_client stops a robot when the controller whose command moves it sent nothing for this long
    watchdog_ms: int = field(default=1500, metadata=bounds(50, 600_000))
    # twin-only mode: `m2hri run` starts nao_client (twin adapter) on loopback itself
    spawn_client: bool = True
    # robot_id -> endpoint, for one nao_client per robot; robots not listed use ``endpoint``
    endpoints: dict[str, str] = field(
        default_factory=dict, hash=False
    )  # hash=False keeps the config hashable
    bind: str = ""
    # key pair names in keys_dir: the controller's, and nao_client's (whose public key the controller pins)
    client_key: str = field(default="controller", metadata=bounds(min_len=1))
    server_key: str = field(default="nao_client", metadata=bounds(min_len=1))
    # nao_client's allow-list of controller public keys; "" means <keys_dir>/authorized
    allow_dir: str = ""
    # a command not started within this time after it was issued never runs; nao_client enforces its own
    # value (a deadline later than issued_at + this is refused), so set the same on both ends
    command_ttl_ms: int = field(default=5000, metadata=bounds(10, 600_000))
    # the longest one action may take (a long sentence, a walk) before the controller gives up
    max_action_s: float = field(default=60.0, metadata=bounds(0.1, 3600))
    # how far ahead of nao_client's clock a command's issued_at may be (clocks must be synchronized)
    max_clock_skew_ms: int = field(default=2000, metadata=bounds(0, 600_000))
    max_message_bytes: int = field(default=65536, metadata=bounds(1024, 16 * 1024 * 1024))
    reply_cache: int = field(default=4096, metadata=bounds(16, 1_000_000))
    queue_depth: int = field(default=32, metadata=bounds(1, 10_000))
    # what nao_client drives: the real NAOs over NAOqi, the PyBullet twin, or a recording fake
    adapter: Literal["qi", "twin", "recording"] = "twin"
    # robot ids this nao_client serves; empty means every agent in the config
    robots: tuple[str, ...] = ()
    # nao_client's journal of started command ids and its record of used approvals (so a restart never
    # runs a command twice, nor makes a used approval good again)
    state_dir: str = "data/nao_client"
    # qi adapter: use ALAnimatedSpeech (speech with body language) instead of ALTextToSpeech
    animated_speech: bool = False
    naoqi_timeout_s: float = field(default=10.0, metadata=bounds(0.1, 600))
    # twin adapter: fraction of each action's real duration it takes (0 = at once, 1 = real time)
    twin_time_scale: float = field(default=0.0, metadata=bounds(0.0, 10.0))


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
        """A copy with whole sections or fields replaced, e.g. ``with_overrides(memory={"long_term": True})``."""
        changes: dict[str, Any] = {}
        for name, value in sections.items():
            current = getattr(self, name)
            if isinstance(value, dict) and dataclasses.is_dataclass(current):
                value = dataclasses.replace(current, **value)
            changes[name] = value
        return dataclasses.replace(self, **changes)


# ---------------------------------------------------------------------------------------------
# Generic conversion of TOML data into the dataclasses above.


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if dataclasses.is_dataclass(tp):
        return "a table"
    if origin in (tuple, list):
        return "an array"
    return getattr(tp, "__name__", str(tp))


def _convert(tp: Any, value: Any, where: str, meta: dict[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(options[0], value, where, meta)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(
                f"{where}: {value!r} is not allowed; use one of {', '.join(map(repr, choices))}"
            )
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        return build_section(tp, value, where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected an array, got {type(value).__name__} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            items = tuple(_convert(args[0], v, f"{where}[{i}]", {}) for i, v in enumerate(value))
        else:
            if len(value) != len(args):
                raise ConfigError(f"{where}: expected an array of {len(args)} values, got {len(value)}")
            items = tuple(
                _convert(a, v, f"{where}[{i}]", {}) for i, (a, v) in enumerate(zip(args, value, strict=True))
            )
        if meta.get("min_len") is not None and len(items) < meta["min_len"]:
            raise ConfigError(f"{where}: needs at least {meta['min_len']} entries")
        return items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table")
        _, vt = typing.get_args(tp)
        return {str(k): _convert(vt, v, f"{where}.{k}", {}) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        # a bool is an int in Python; in a config it is a mistake
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {type(value).__name__} {value!r}")
        _check_range(value, where, meta)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        _check_range(float(value), where, meta)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {type(value).__name__} {value!r}")
        if meta.get("min_len") and len(value.strip()) < meta["min_len"]:
            raise ConfigError(f"{where}: must not be empty")
        return value
    raise ConfigError(f"{where}: unsupported type {tp!r}")  # pragma: no cover - programming error


def _check_range(value: float, where: str, meta: dict[str, Any]) -> None:
    low, high = meta.get("low"), meta.get("high")
    if (low is not None and value < low) or (high is not None and value > high):
        raise ConfigError(f"{where}: {value!r} is out of range; allowed {low}..{high}")


def build_section(cls: type, data: dict[str, Any], where: str) -> Any:
    """Converts ``data`` into the config dataclass ``cls``; errors name ``where`` and the key."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r}; allowed keys are {', '.join(sorted(fields))}"
        )
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{where}.{name}" if where else name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{key}: missing; expected {_type_name(hints[name])}")
            continue
        kwargs[name] = _convert(hints[name], data[name], key, dict(f.metadata))
    return cls(**kwargs)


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
    robots = [a.robot_id for a in cfg.agents]
    if len(set(robots)) != len(robots):
        raise ConfigError(f"{source}: agents: robot_id values must be unique, got {robots}")
    for check in (_check_room, _check_twin, _check_bridge):
        problem = check(cfg)
        if problem:
            raise ConfigError(f"{source}: {problem}")
    return dataclasses.replace(cfg, source=source)


def _check_room(cfg: AppConfig) -> str | None:
    """Every pose inside the room (centred on 0, 0), so the twin never starts with a robot in a wall."""
    w, d = cfg.twin.room_m
    if w <= 0 or d <= 0:
        return f"twin.room_m: {[w, d]} must be two sizes above 0 (width, depth in metres)"
    poses = [(f"agents[{i}].pose", a.pose) for i, a in enumerate(cfg.agents)] + [("twin.user_pose", cfg.twin.user_pose)]
    for key, (x, y, _) in poses:
        if abs(x) > w / 2 or abs(y) > d / 2:
            return f"{key}: ({x:g}, {y:g}) is outside the {w:g} x {d:g} m room (twin.room_m, centred on 0, 0)"
    return None


def _check_twin(cfg: AppConfig) -> str | None:
    from twin.library import load_behaviours

    postures = load_behaviours().postures
    if cfg.twin.initial_posture not in postures:
        return f"twin.initial_posture: {cfg.twin.initial_posture!r} is not a posture; use one of {', '.join(sorted(postures))}"
    if cfg.perception.camera == "twin" and not cfg.twin.enabled:
        return 'perception.camera: "twin" needs twin.enabled = true (the twin renders the head cameras)'
    return None


def _check_bridge(cfg: AppConfig) -> str | None:
    """Endpoints well formed; loopback where nao_client is started here or the link is plain ZMQ."""
    from m2hri_edge.bridge.local import check_local_endpoint
    from m2hri_edge.bridge.security import SecurityError, check_endpoint, is_loopback

    b = cfg.bridge
    named = [("bridge.endpoint", b.endpoint)] + ([("bridge.bind", b.bind)] if b.bind else [])
    named += [(f"bridge.endpoints.{robot}", e) for robot, e in b.endpoints.items()]
    try:
        for key, endpoint in named:
            check_endpoint(endpoint, key)
        if cfg.execution.executor == "bridge" and b.spawn_client:
            check_local_endpoint(*((b.bind, "bridge.bind") if b.bind else (b.endpoint, "bridge.endpoint")))
    except SecurityError as exc:
        return str(exc)
    for key, endpoint in named:
        if b.insecure and not is_loopback(endpoint):
            return f"{key}: bridge.insecure = true is only allowed on loopback, not on {endpoint!r}"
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
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    for section, values in (overrides or {}).items():
        if not isinstance(data.get(section, {}), dict) or not isinstance(values, dict):
            raise ConfigError(f"{path}: override of {section!r} must be a table")
        data[section] = {**data.get(section, {}), **values}
    return config_from_dict(data, str(path) + (" (with overrides)" if overrides else ""))
