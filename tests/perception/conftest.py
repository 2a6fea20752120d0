"""Shared fixtures of the perception tests: speech WAVs, configs, real models (skipped if missing)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.config import AgentConfig, AppConfig, PerceptionConfig, Personality

SPEECH = Path(__file__).resolve().parents[1] / "fixtures" / "speech"


def model_path(name: str) -> Path:
    """The installed model ``name``, or a skip saying how to install it."""
    from m2hri_edge.models import ModelError, resolve

    try:
        return resolve(name)
    except ModelError as exc:
        pytest.skip(f"model {name} is not installed; run `m2hri models install {name}` ({exc})")


@pytest.fixture(scope="session")
def installed_model():
    """``installed_model(name)`` -> the model's path, or a skip naming the install command."""
    return model_path


@pytest.fixture(scope="session")
def speech_index() -> dict[str, dict[str, str]]:
    """file name -> {"text", "voice", "wpm"} of the committed espeak-ng WAVs."""
    return json.loads((SPEECH / "index.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def user_lines(speech_index: dict[str, dict[str, str]]) -> list[tuple[Path, str]]:
    """(wav path, reference text) of the robot-directed user sentences."""
    return [
        (SPEECH / name, meta["text"])
        for name, meta in sorted(speech_index.items())
        if name.startswith("user_")
    ]


@pytest.fixture(scope="session")
def directed_lines(speech_index: dict[str, dict[str, str]]) -> list[tuple[Path, str]]:
    """All robot-directed sentences: the user lines and the scenario turns that name a robot."""
    return [(SPEECH / n, m["text"]) for n, m in sorted(speech_index.items()) if not n.startswith("robot_")]


@pytest.fixture(scope="session")
def tiny_asr():
    from m2hri_edge.perception.asr import Transcriber

    return Transcriber(model_path("whisper-tiny-en"), threads=2)


@pytest.fixture(scope="session")
def base_asr():
    from m2hri_edge.perception.asr import Transcriber

    return Transcriber(model_path("whisper-base"), threads=2)


@pytest.fixture(scope="session")
def cue_extractor():
    pytest.importorskip("cv2", reason="camera cues need opencv-python-headless<5 (the vision extra)")
    from m2hri_edge.perception.camera import CueExtractor

    return CueExtractor()


@pytest.fixture(scope="session")
def astronaut() -> np.ndarray:
    """scikit-image's astronaut photo (public domain, NASA): one frontal face."""
    data = pytest.importorskip("skimage.data", reason="the face photo comes from scikit-image")
    return np.ascontiguousarray(data.astronaut())


def _two_agent_config(**perception: object) -> AppConfig:
    """Two agents facing the user, with ``perception`` overrides."""
    p = Personality(openness=3, conscientiousness=3, extraversion=3, agreeableness=3, neuroticism=3)
    return AppConfig(
        agents=(
            AgentConfig(name="Nova", personality=p, robot_id="nao_a", aliases=("Nova bot",)),
            AgentConfig(name="Echo", personality=p, robot_id="nao_b"),
        ),
        perception=PerceptionConfig(**perception),  # type: ignore[arg-type]
    )


@pytest.fixture(scope="session")
def make_config():
    """``make_config(**perception_overrides)`` -> an AppConfig with agents Nova (nao_a) and Echo (nao_b)."""
    return _two_agent_config


IMAGES = Path(__file__).resolve().parents[1] / "fixtures" / "images"

_CHAT_TEMPLATE = (
    "{% for m in messages %}{{ m['role'].upper() }}: {% for c in m['content'] %}"
    "{% if c['type'] == 'image' %}<image>\n{% else %}{{ c['text'] }}{% endif %}{% endfor %}\n{% endfor %}"
    "{% if add_generation_prompt %}ASSISTANT:{% endif %}"
)


@pytest.fixture(scope="session")
def tiny_vlm_dir(tmp_path_factory) -> Path:
    """A 0.3 MB random-weight LLaVA (2-layer CLIP tower, 2-layer Llama) saved like a real model."""
    torch = pytest.importorskip("torch")
    transformers = pytest.importorskip("transformers")
    pytest.importorskip("PIL")
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers.models.clip import CLIPImageProcessorPil

    bpe = Tokenizer(models.BPE(unk_token=None))
    bpe.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    bpe.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=300,
        special_tokens=["<pad>", "<s>", "</s>", "<image>"],
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
    )
    bpe.train_from_iterator(
        ["a person is waving at the robot", "nobody is in the room", "the user looks at you and smiles"],
        trainer,
    )
    tok = transformers.PreTrainedTokenizerFast(
        tokenizer_object=bpe,
        bos_token="<s>",
        eos_token="</s>",
        pad_token="<pad>",
        extra_special_tokens={"image_token": "<image>"},
    )
    processor = transformers.LlavaProcessor(
        image_processor=CLIPImageProcessorPil(
            size={"shortest_edge": 32}, crop_size={"height": 32, "width": 32}
        ),
        tokenizer=tok,
        patch_size=8,
        vision_feature_select_strategy="default",
        num_additional_image_tokens=1,
        chat_template=_CHAT_TEMPLATE,
    )
    vision = transformers.CLIPVisionConfig(
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=2,
        num_attention_heads=2,
        image_size=32,
        patch_size=8,
    )
    text = transformers.LlamaConfig(
        vocab_size=len(tok),
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=2,
        num_attention_heads=2,
        num_key_value_heads=2,
        max_position_embeddings=256,
        bos_token_id=tok.bos_token_id,
        eos_token_id=tok.eos_token_id,
        pad_token_id=tok.pad_token_id,
    )
    config = transformers.LlavaConfig(
        vision_config=vision,
        text_config=text,
        image_token_index=tok.convert_tokens_to_ids("<image>"),
        vision_feature_select_strategy="default",
        vision_feature_layer=-1,
        image_seq_length=16,
    )
    torch.manual_seed(0)
    out = tmp_path_factory.mktemp("tiny_llava")
    transformers.LlavaForConditionalGeneration(config).save_pretrained(out)
    processor.save_pretrained(out)
    return out


@pytest.fixture(scope="session")
def fixture_image():
    """Loads one of tests/fixtures/images/*.png as H x W x 3 uint8 RGB."""
    image = pytest.importorskip("PIL.Image")

    def load(name: str) -> np.ndarray:
        return np.asarray(image.open(IMAGES / name).convert("RGB"))

    return load
