"""Audio helpers shared by the recognizer and the microphone: loading, converting, levels.

Everything works on mono float32 arrays in [-1, 1] at :data:`SAMPLE_RATE` (what Whisper expects).
"""

from __future__ import annotations

import os
import wave
from pathlib import Path

import numpy as np

SAMPLE_RATE = 16_000
AudioInput = str | os.PathLike[str] | np.ndarray


class AudioError(ValueError):
    """Audio that cannot be used: missing file, wrong shape or dtype, unreadable format."""


def to_mono_float(samples: np.ndarray, sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    """Converts int16/float arrays of shape (n,) or (n, channels) to mono float32 at 16 kHz.

    Raises:
        AudioError: for an unsupported dtype or shape, or non-finite samples.
    """
    a = np.asarray(samples)
    if a.ndim == 2:
        a = a.mean(axis=1) if a.shape[1] <= 8 else a.mean(axis=0)
    if a.ndim != 1:
        raise AudioError(f"audio must be a 1-D array or (samples, channels), got shape {a.shape}")
    if a.dtype == np.int16:
        out = a.astype(np.float32) / 32768.0
    elif a.dtype == np.int32:
        out = a.astype(np.float32) / 2147483648.0
    elif np.issubdtype(a.dtype, np.floating):
        out = a.astype(np.float32, copy=False)
    else:
        raise AudioError(f"audio dtype must be int16, int32 or float, got {a.dtype}")
    if out.size and not np.isfinite(out).all():
        raise AudioError("audio contains NaN or infinite samples")
    if sample_rate != SAMPLE_RATE:
        out = resample(out, sample_rate, SAMPLE_RATE)
    return out


def resample(samples: np.ndarray, rate_in: int, rate_out: int) -> np.ndarray:
    """Linear-interpolation resampling; adequate for speech going into a 16 kHz recognizer."""
    if rate_in <= 0 or rate_out <= 0:
        raise AudioError(f"sample rates must be positive, got {rate_in} -> {rate_out}")
    if rate_in == rate_out or samples.size == 0:
        return samples.astype(np.float32, copy=False)
    n_out = int(round(samples.size * rate_out / rate_in))
    t_out = np.arange(n_out, dtype=np.float64) * (rate_in / rate_out)
    return np.interp(t_out, np.arange(samples.size), samples).astype(np.float32)


def read_wav(path: str | os.PathLike[str]) -> np.ndarray:
    """Reads a PCM WAV file (8/16/32-bit, any rate, any channels) as mono float32 at 16 kHz.

    Raises:
        AudioError: when the file is missing or not a PCM WAV.
    """
    p = Path(path)
    if not p.is_file():
        raise AudioError(f"{p}: no such audio file")
    try:
        with wave.open(str(p), "rb") as w:
            width, channels, rate = w.getsampwidth(), w.getnchannels(), w.getframerate()
            raw = w.readframes(w.getnframes())
    except (wave.Error, EOFError) as exc:
        raise AudioError(f"{p}: not a PCM WAV file ({exc})") from None
    if width == 1:
        data = (np.frombuffer(raw, dtype=np.uint8).astype(np.float32) - 128.0) / 128.0
    elif width == 2:
        data = np.frombuffer(raw, dtype="<i2").astype(np.float32) / 32768.0
    elif width == 4:
        data = np.frombuffer(raw, dtype="<i4").astype(np.float32) / 2147483648.0
    else:
        raise AudioError(f"{p}: {8 * width}-bit WAV is not supported; use 8, 16 or 32-bit PCM")
    if channels > 1:
        data = data.reshape(-1, channels).mean(axis=1)
    return resample(data, rate, SAMPLE_RATE)


def write_wav(path: str | os.PathLike[str], samples: np.ndarray, sample_rate: int = SAMPLE_RATE) -> None:
    """Writes mono float samples as a 16-bit PCM WAV."""
    pcm = (np.clip(np.asarray(samples, dtype=np.float32), -1.0, 1.0) * 32767.0).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sample_rate)
        w.writeframes(pcm.tobytes())


def load_audio(audio: AudioInput) -> np.ndarray:
    """A path (WAV natively; other formats through faster-whisper's decoder) or an array -> 16 kHz mono."""
    if isinstance(audio, np.ndarray):
        return to_mono_float(audio)
    p = Path(audio)
    if p.suffix.lower() == ".wav":
        try:
            return read_wav(p)
        except AudioError:
            if not p.is_file():
                raise
            # compressed or float WAV: fall through to the general decoder
    if not p.is_file():
        raise AudioError(f"{p}: no such audio file")
    try:
        from faster_whisper.audio import decode_audio
    except ImportError as exc:  # pragma: no cover - the asr extra is missing
        raise AudioError(f"{p}: only PCM WAV can be read without faster-whisper ({exc})") from None
    try:
        return np.asarray(decode_audio(str(p), sampling_rate=SAMPLE_RATE), dtype=np.float32)
    except Exception as exc:  # av raises its own error types for each container problem
        raise AudioError(f"{p}: cannot decode audio: {exc}") from None


def level_db(samples: np.ndarray) -> float:
    """RMS level in dBFS (-120 for digital silence)."""
    if samples.size == 0:
        return -120.0
    rms = float(np.sqrt(np.mean(np.square(samples, dtype=np.float64))))
    return 20.0 * np.log10(max(rms, 1e-6))
