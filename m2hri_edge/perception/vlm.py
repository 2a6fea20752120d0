"""A local vision-language model that describes a robot's camera frame in one sentence.

The backend loads any transformers image-text-to-text model saved with ``save_pretrained`` (LLaVA
family, SmolVLM-style) from a local folder: a manifest name resolved by the model manager, or a path.
Nothing is downloaded (``local_files_only``). torch and transformers are imported when a model is
loaded, so importing this module is cheap. No VLM weights are available offline on the project's
machines, so the default configuration uses camera cues (``perception.vision = "cues"``) and the
tests build a tiny random-weight LLaVA to run the real loading and generation path.

Example::

    vlm = TransformersVLM(resolve_model("my-llava"))
    vlm.describe(frame).text   # "A person waves at the robot."
"""

from __future__ import annotations

import os
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from m2hri_edge.perception.camera import as_frames
from m2hri_edge.types import Record

DEFAULT_PROMPT = "Describe the person in front of you and what they are doing, in one sentence."


class VisionError(RuntimeError):
    """The vision model could not be loaded or failed on a frame."""


@dataclass(frozen=True)
class SceneDescription(Record):
    """What the model said about one frame.

    Attributes:
        text: the cleaned description (one line, at most ``max_chars``).
        tokens: number of generated tokens.
        latency_s: wall time of preprocessing and generation.
        first_top: the five most likely first tokens with their log-probabilities; shows the image
            reached the model (different frames give different distributions).
    """

    text: str
    tokens: int
    latency_s: float
    first_top: tuple[tuple[str, float], ...] = ()


@runtime_checkable
class SceneDescriber(Protocol):
    """A vision backend: one frame in, one grounded sentence out.

    Example:
        >>> describer.describe(frame, "Who is there?").text
        'A person stands in front of the robot.'
    """

    def describe(self, frame: np.ndarray, prompt: str | None = None) -> SceneDescription:
        """Describes ``frame`` (H x W x 3 uint8 RGB) following ``prompt``."""
        ...


_CONTROL = re.compile(r"[\x00-\x1f\x7f]+")


def clean_description(text: str, max_chars: int = 240) -> str:
    """One printable line, cut at a word boundary, for prompts and transcripts."""
    line = " ".join(_CONTROL.sub(" ", text).replace("\ufffd", " ").split())
    if len(line) > max_chars:
        line = line[:max_chars].rsplit(" ", 1)[0] + "..."
    return line


class TransformersVLM:
    """A transformers vision-language model run on the CPU with greedy decoding.

    Args:
        model_dir: a folder holding the model and its processor.
        max_new_tokens: cap on the description's length in tokens.
        prompt: the default instruction.
        max_chars: the description is cut to this many characters.
    """

    def __init__(
        self,
        model_dir: str | os.PathLike[str],
        *,
        max_new_tokens: int = 32,
        prompt: str = DEFAULT_PROMPT,
        max_chars: int = 240,
    ) -> None:
        path = Path(model_dir)
        if not (path / "config.json").is_file():
            raise VisionError(f"{path}: not a transformers model folder (no config.json)")
        try:
            import torch
            from transformers import AutoModelForImageTextToText, AutoProcessor
        except ImportError as exc:
            raise VisionError(f"the vlm backend needs torch and transformers ({exc})") from None
        try:
            self.processor = AutoProcessor.from_pretrained(str(path), local_files_only=True)
            self.model = AutoModelForImageTextToText.from_pretrained(str(path), local_files_only=True).eval()
        except (OSError, ValueError, KeyError) as exc:
            raise VisionError(f"{path}: cannot load the vision model: {exc}") from None
        self._torch = torch
        self.model_dir = path
        self.max_new_tokens = max_new_tokens
        self.prompt = prompt
        self.max_chars = max_chars
        # one model object, many callers (two robots): generation is not re-entrant
        self._lock = threading.Lock()

    def _prompt_text(self, instruction: str) -> str:
        messages = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": instruction}]}]
        if getattr(self.processor, "chat_template", None):
            return str(self.processor.apply_chat_template(messages, add_generation_prompt=True))
        image_token = getattr(self.processor, "image_token", "<image>")
        return f"USER: {image_token}\n{instruction} ASSISTANT:"

    def describe(self, frame: np.ndarray, prompt: str | None = None) -> SceneDescription:
        """Describes the frame (the last frame of a clip).

        Raises:
            FrameError: for a frame of the wrong shape or dtype.
            VisionError: when generation fails.
        """
        from PIL import Image

        t0 = time.perf_counter()
        image = Image.fromarray(np.ascontiguousarray(as_frames(frame)[-1]))
        text = self._prompt_text(prompt or self.prompt)
        torch = self._torch
        with self._lock:
            try:
                inputs: Any = self.processor(images=image, text=text, return_tensors="pt")
                with torch.inference_mode():
                    out = self.model.generate(
                        **inputs,
                        max_new_tokens=self.max_new_tokens,
                        do_sample=False,
                        output_scores=True,
                        return_dict_in_generate=True,
                    )
            except (RuntimeError, ValueError, IndexError) as exc:
                raise VisionError(
                    f"vision model failed on a {image.width}x{image.height} frame: {exc}"
                ) from None
        new = out.sequences[0, inputs["input_ids"].shape[1] :]
        decoded = self.processor.decode(new, skip_special_tokens=True)
        first_top: tuple[tuple[str, float], ...] = ()
        if out.scores:
            logp = torch.log_softmax(out.scores[0][0].float(), dim=-1)
            vals, ids = torch.topk(logp, k=min(5, logp.numel()))
            first_top = tuple(
                (self.processor.decode([int(i)]), round(float(v), 5)) for v, i in zip(vals, ids, strict=True)
            )
        return SceneDescription(
            clean_description(decoded, self.max_chars), int(new.numel()), time.perf_counter() - t0, first_top
        )
