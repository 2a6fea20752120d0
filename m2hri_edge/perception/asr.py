"""Speech recognition with faster-whisper, tuned so that silence and noise give no words.

Whisper, asked to transcribe something that is not speech, happily invents a plausible sentence
("Thank you."). Three guards stop that: the Silero VAD filter inside faster-whisper cuts non-speech
before decoding; ``condition_on_previous_text=False`` stops one invented segment from seeding the next;
and every decoded segment is checked against Whisper's own no-speech probability, its mean token
log-probability and its compression ratio (repetitive loops compress well), and dropped when any of
them says the words are not trustworthy. What was dropped, and why, is reported in
:class:`TranscriptInfo` so a transcript shows it.

Speed on short commands: faster-whisper pads every input to Whisper's 30 s window, so a 2 s command
costs as much to encode as 30 s of audio. CTranslate2's encoder also accepts shorter inputs, so after
the VAD a short utterance is encoded in a window of ``speech + window_margin_s`` (at least
``window_min_s``) and decoded greedily in one pass. Tighter windows than that make Whisper miss the end
of the text and repeat itself, so the short decode is kept only when it ended on its own, is not
repetitive and is confident (mean token log-probability at least ``window_logprob_min``: a short window
can lose a leading word that the 30 s window hears); otherwise the same audio goes through
faster-whisper's ordinary 30 s path (``TranscriptInfo.window_s`` says which was used).

Example::

    asr = Transcriber(resolve_model("whisper-tiny-en"))
    text, info = asr.transcribe("hello.wav")
"""

from __future__ import annotations

import dataclasses
import os
import re
import threading
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from m2hri_edge.perception.audio import SAMPLE_RATE, AudioInput, load_audio
from m2hri_edge.types import Record

if TYPE_CHECKING:
    from m2hri_edge.config import PerceptionConfig


class ASRError(RuntimeError):
    """The recognizer could not be loaded or failed on an input."""


def resolve_model(name_or_path: str) -> Path:
    """A manifest name or an existing path -> a local path, through the model manager.

    Raises:
        ASRError: when the name is unknown or not installed; the message says how to install it.
    """
    if not name_or_path.strip():
        raise ASRError("no model configured (empty name)")
    p = Path(name_or_path).expanduser()
    if p.exists():
        return p
    from m2hri_edge.models import ModelError, resolve

    try:
        return resolve(name_or_path)
    except ModelError as exc:
        raise ASRError(str(exc)) from None


@dataclass(frozen=True)
class Segment(Record):
    """One decoded stretch of speech and the recognizer's confidence in it."""

    start_s: float
    end_s: float
    text: str
    avg_logprob: float
    no_speech_prob: float
    compression_ratio: float
    rejected: str = ""


@dataclass(frozen=True)
class TranscriptInfo(Record):
    """What the recognizer did with one input.

    Attributes:
        duration_s: length of the audio.
        speech_s: audio left after the VAD filter.
        elapsed_s: wall time of decoding (model load excluded).
        segments: every decoded segment; ``rejected`` is non-empty for the dropped ones.
        language: the language decoded.
        window_s: the encoder window the accepted decode used (30 is Whisper's full window).
    """

    duration_s: float
    speech_s: float
    elapsed_s: float
    segments: tuple[Segment, ...]
    language: str
    window_s: float = 30.0

    @property
    def rtf(self) -> float:
        """Real-time factor: decoding time over audio length (below 1 is faster than real time)."""
        return self.elapsed_s / self.duration_s if self.duration_s > 0 else 0.0

    @property
    def rejected(self) -> tuple[Segment, ...]:
        return tuple(s for s in self.segments if s.rejected)


class Transcriber:
    """A faster-whisper model with hallucination guards. Thread-safe (calls are serialized).

    Args:
        model_path: a CTranslate2 Whisper folder (see :func:`resolve_model`).
        threads: CPU threads for decoding.
        beam_size: 1 is greedy decoding, which is faster and on short commands as accurate.
        language: forced language code; "" lets Whisper detect it.
        no_speech_max: drop a segment whose no-speech probability is above this.
        logprob_min: drop a segment whose mean token log-probability is below this.
        compression_max: drop a segment whose text compresses better than this (a repetition loop).
        vad: run the Silero VAD filter before decoding.
        hotwords: names to favour (the robots', enrolled users'): espeak-ng "Nova" is otherwise heard
            as "No, but" by tiny.en. Passed to Whisper as a prefix prompt on every window.
        window_min_s: shortest encoder window for the short-utterance path (see the module docstring).
        window_margin_s: silence the short window leaves after the speech; 0 turns the short path off
            (always the 30 s window).
        window_logprob_min: a short-window decode less confident than this is redone in 30 s.
    """

    def __init__(
        self,
        model_path: str | os.PathLike[str],
        *,
        threads: int = 2,
        beam_size: int = 1,
        language: str = "en",
        no_speech_max: float = 0.6,
        logprob_min: float = -1.0,
        compression_max: float = 2.4,
        vad: bool = True,
        hotwords: Sequence[str] = (),
        window_min_s: float = 12.0,
        window_margin_s: float = 6.0,
        window_logprob_min: float = -0.45,
    ) -> None:
        path = Path(model_path)
        if not (path / "model.bin").is_file():
            raise ASRError(f"{path}: not a CTranslate2 Whisper model folder (no model.bin)")
        try:
            from faster_whisper import WhisperModel
        except ImportError as exc:
            raise ASRError(
                f"faster-whisper is not installed ({exc}); pip install 'm2hri-edge[asr]'"
            ) from None
        try:
            self._model = WhisperModel(str(path), device="cpu", compute_type="int8", cpu_threads=threads)
        except Exception as exc:  # ctranslate2 raises RuntimeError/ValueError for a corrupt model
            raise ASRError(f"{path}: cannot load Whisper model: {exc}") from None
        self.model_path = path
        self.beam_size = beam_size
        self.language = language or None
        self.no_speech_max = no_speech_max
        self.logprob_min = logprob_min
        self.compression_max = compression_max
        self.vad = vad
        self.hotwords = tuple(w.strip() for w in hotwords if w.strip())
        self.window_min_s = window_min_s
        self.window_margin_s = window_margin_s
        self.window_logprob_min = window_logprob_min
        self._lock = threading.Lock()
        self._tokenizer: Any = None

    @classmethod
    def from_config(cls, cfg: PerceptionConfig, hotwords: Sequence[str] = ()) -> Transcriber:
        """Builds the recognizer named by ``cfg.asr_model``."""
        return cls(
            resolve_model(cfg.asr_model),
            threads=cfg.asr_threads,
            beam_size=cfg.asr_beam_size,
            language=cfg.asr_language,
            no_speech_max=cfg.asr_no_speech_max,
            logprob_min=cfg.asr_logprob_min,
            compression_max=cfg.asr_compression_max,
            hotwords=hotwords,
        )

    def _verdict(self, seg: Any) -> str:
        if seg.no_speech_prob > self.no_speech_max:
            return f"no_speech_prob {seg.no_speech_prob:.2f} > {self.no_speech_max}"
        if seg.avg_logprob < self.logprob_min:
            return f"avg_logprob {seg.avg_logprob:.2f} < {self.logprob_min}"
        if seg.compression_ratio > self.compression_max:
            return f"compression_ratio {seg.compression_ratio:.2f} > {self.compression_max}"
        if not any(ch.isalnum() for ch in seg.text):
            return "no words"
        return ""

    def _short(self, samples: np.ndarray) -> tuple[float, float, Segment | None] | None:
        """(speech_s, window_s, segment) from the short-window path, or None to take the 30 s path.

        No speech after the VAD gives (0, 0, None): nothing to decode.
        """
        if self.window_margin_s <= 0:
            return None
        speech, start_s, end_s = self._speech(samples)
        speech_s = speech.size / SAMPLE_RATE
        if speech.size < SAMPLE_RATE // 10:
            return 0.0, 0.0, None
        window = self._window_s(speech_s)
        if window is None:
            return None
        seg = self._decode_window(speech, window, start_s, end_s)
        if seg is None:
            return None
        return speech_s, window, dataclasses.replace(seg, rejected=self._verdict(seg))

    def _speech(self, samples: np.ndarray) -> tuple[np.ndarray, float, float]:
        """The VAD's speech regions joined, and where the first starts and the last ends (s)."""
        if not self.vad:
            return samples, 0.0, samples.size / SAMPLE_RATE
        from faster_whisper.vad import VadOptions, collect_chunks, get_speech_timestamps

        stamps = get_speech_timestamps(samples, VadOptions())
        if not stamps:
            return samples[:0], 0.0, 0.0
        chunks, _ = collect_chunks(samples, stamps)
        return np.concatenate(chunks), stamps[0]["start"] / SAMPLE_RATE, stamps[-1]["end"] / SAMPLE_RATE

    def _window_s(self, speech_s: float) -> float | None:
        """The short encoder window for ``speech_s`` of speech, or None for the full 30 s path."""
        if self.window_margin_s <= 0:
            return None
        window = max(self.window_min_s, speech_s + self.window_margin_s)
        return window if window < 30.0 else None

    def _decode_window(
        self, speech: np.ndarray, window_s: float, start_s: float, end_s: float
    ) -> Segment | None:
        """One greedy decode of ``speech`` in a ``window_s``
        encoder window; None when it is not to be trusted."""
        import ctranslate2
        from faster_whisper.audio import pad_or_trim
        from faster_whisper.tokenizer import Tokenizer

        model = self._model
        if self._tokenizer is None:
            self._tokenizer = Tokenizer(
                model.hf_tokenizer,
                model.model.is_multilingual,
                task="transcribe",
                language=self.language or "en",
            )
        tok = self._tokenizer
        frames = pad_or_trim(model.feature_extractor(speech), int(window_s * 100))
        encoded = model.model.encode(ctranslate2.StorageView.from_array(np.ascontiguousarray(frames[None])))
        prompt = model.get_prompt(tok, [], without_timestamps=True, hotwords=", ".join(self.hotwords) or None)
        # about 3 words (4 tokens) a second of speech; a decode that needs far more is looping
        budget = int(8 * speech.size / SAMPLE_RATE) + 16
        result = model.model.generate(
            encoded,
            [prompt],
            beam_size=1,
            max_length=len(prompt) + budget,
            return_scores=True,
            return_no_speech_prob=True,
            suppress_blank=True,
            suppress_tokens=[-1],
        )[0]
        tokens = result.sequences_ids[0]
        if len(tokens) >= budget:
            return None
        text = tok.decode(tokens).strip()
        seg = Segment(
            round(start_s, 3),
            round(end_s, 3),
            text,
            round(result.scores[0] * len(tokens) / (len(tokens) + 1), 3),
            round(result.no_speech_prob, 3),
            round(_compression_ratio(text), 3),
        )
        if _repeats_itself(text) or seg.compression_ratio > self.compression_max:
            return None
        if seg.avg_logprob < self.window_logprob_min:
            return None
        return seg

    def transcribe(self, audio: AudioInput) -> tuple[str, TranscriptInfo]:
        """Transcribes a WAV path (or any format ffmpeg/av reads) or a 16 kHz mono array.

        Returns:
            The accepted text ("" for silence or noise) and what the recognizer did.

        Raises:
            AudioError: the input cannot be read.
            ASRError: decoding failed.
        """
        samples = load_audio(audio)
        duration = samples.size / SAMPLE_RATE
        if samples.size < SAMPLE_RATE // 10:
            return "", TranscriptInfo(duration, 0.0, 0.0, (), self.language or "")
        t0 = time.perf_counter()
        with self._lock:
            try:
                short = self._short(samples)
            except Exception as exc:  # ctranslate2 errors are plain RuntimeErrors
                raise ASRError(f"Whisper failed on {duration:.1f} s of audio: {exc}") from None
            if short is not None:
                speech_s, window_s, seg = short
                text = seg.text if seg is not None and not seg.rejected else ""
                segments: tuple[Segment, ...] = () if seg is None else (seg,)
                info = TranscriptInfo(
                    duration, speech_s, time.perf_counter() - t0, segments, self.language or "", window_s
                )
                return text, info
            try:
                raw, info = self._model.transcribe(
                    samples,
                    language=self.language,
                    beam_size=self.beam_size,
                    vad_filter=self.vad,
                    condition_on_previous_text=False,
                    without_timestamps=True,
                    temperature=0.0,
                    hotwords=", ".join(self.hotwords) or None,
                )
                decoded = list(raw)  # the generator decodes lazily
            except Exception as exc:  # ctranslate2 errors are plain RuntimeErrors
                raise ASRError(f"Whisper failed on {duration:.1f} s of audio: {exc}") from None
        elapsed = time.perf_counter() - t0
        segments = tuple(
            Segment(
                round(s.start, 3),
                round(s.end, 3),
                s.text.strip(),
                round(s.avg_logprob, 3),
                round(s.no_speech_prob, 3),
                round(s.compression_ratio, 3),
                self._verdict(s),
            )
            for s in decoded
        )
        text = " ".join(s.text for s in segments if not s.rejected).strip()
        speech_s = float(getattr(info, "duration_after_vad", duration) or 0.0)
        return text, TranscriptInfo(duration, speech_s, elapsed, segments, info.language)


def _compression_ratio(text: str) -> float:
    """Whisper's repetition measure: text length over its zlib-compressed length."""
    data = text.encode("utf-8")
    return len(data) / len(zlib.compress(data)) if data else 0.0


def _repeats_itself(text: str) -> bool:
    """True when a run of three or more words comes twice in a row (a decoding loop)."""
    words = re.findall(r"[a-z0-9']+", text.lower())
    n = len(words)
    return any(
        words[i : i + size] == words[i + size : i + 2 * size]
        for size in range(3, n // 2 + 1)
        for i in range(n - 2 * size + 1)
    )
