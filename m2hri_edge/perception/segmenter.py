"""Streaming speech endpointing and barge-in detection on raw microphone samples (numpy only).

:class:`UtteranceSegmenter` cuts a live stream into utterances: speech starts when the frame level
stays above an adaptive noise floor for ``onset_ms``, and ends after ``end_silence_ms`` of quiet. The
floor is calibrated on the first frames and then follows the room (falls fast, rises slowly), so a
stationary fan or hiss never opens an utterance.

:class:`BargeInDetector` answers one question while a robot is talking: is the *user* speaking too? The
microphone also hears the robot, so a plain level test would let the robot interrupt itself. When the robot's
playback signal is available (the reference), the detector estimates the echo path from reference to
microphone (a coarse delay by cross-correlation, then a short FIR filter fitted by recursive least squares
while only the robot talks) and subtracts the predicted echo. What is left is the user plus an echo residual,
mostly the room's reverberation beyond the filter. That tail outlives each syllable, so the residual is judged
against the echo's envelope (its peak over the last ``envelope_ms``) less a learned echo return loss
enhancement (ERLE); user speech is residual energy ``margin_db`` above that expectation, sustained for
``trigger_ms``. Adaptation freezes while the user talks (double-talk), so the user's voice is not learned as
echo. Without a reference it falls back to requiring the microphone to be ``margin_db`` louder than the
robot's own level measured during warm-up (``no_ref_margin_db``), which is weaker: a user speaking at the
robot's level is not heard (docs/BENCHMARKS.md has the figures).
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from m2hri_edge.perception.audio import SAMPLE_RATE, level_db, to_mono_float

_BLAS: Any = None


def _blas_single_thread() -> contextlib.AbstractContextManager[Any]:
    """Limits OpenBLAS to one thread for the echo model's many small solves.

    On two busy cores a threaded 128 x 128 solve spent ~40 ms waiting for its second thread (0.2 ms
    single-threaded), so the detector fell behind real time. threadpoolctl is optional.
    """
    global _BLAS
    if _BLAS is None:
        try:
            from threadpoolctl import ThreadpoolController

            _BLAS = ThreadpoolController()
        except ImportError:
            _BLAS = False
    return _BLAS.limit(limits=1, user_api="blas") if _BLAS else contextlib.nullcontext()


@dataclass(frozen=True)
class Utterance:
    """One detected stretch of speech. Times are seconds since the stream started.

    Attributes:
        audio: the samples, with ``pre_roll_ms`` before the onset and a short tail after the end.
        start_s: speech onset.
        end_s: end of the last voiced frame.
        detected_s: when the segmenter declared the end (``end_s`` + the silence it waited for).
        truncated: True when it was cut at ``max_utterance_s`` rather than by silence.
    """

    audio: np.ndarray
    start_s: float
    end_s: float
    detected_s: float
    truncated: bool = False

    @property
    def end_delay_s(self) -> float:
        """End-of-speech detection delay: from the last voiced frame to the decision."""
        return self.detected_s - self.end_s


class _FrameBuffer:
    """Turns arbitrary-size chunks into fixed-size frames."""

    def __init__(self, frame_len: int) -> None:
        self.frame_len = frame_len
        self._pending = np.zeros(0, dtype=np.float32)

    def push(self, samples: np.ndarray) -> list[np.ndarray]:
        data = np.concatenate([self._pending, samples]) if self._pending.size else samples
        n = data.size // self.frame_len
        frames = [data[i * self.frame_len : (i + 1) * self.frame_len] for i in range(n)]
        self._pending = data[n * self.frame_len :].copy()
        return frames

    def clear(self) -> None:
        self._pending = np.zeros(0, dtype=np.float32)


class UtteranceSegmenter:
    """Energy endpointing with an adaptive noise floor.

    Args:
        sample_rate: rate of the samples fed in (converted to 16 kHz internally).
        frame_ms: analysis frame.
        end_silence_ms: quiet needed after speech to end an utterance (the main latency knob).
        min_speech_ms: shorter voiced bursts (a cough, a door) are discarded.
        max_utterance_s: an utterance is cut here even if speech goes on.
        margin_db: how far above the noise floor a frame must be to count as voiced.
        min_level_db: frames below this absolute level are never voiced.
        onset_ms: consecutive voiced time needed to open an utterance.
        pre_roll_ms: audio kept from before the onset (word starts are quiet).
        calibration_ms: the first audio only sets the noise floor.

    Example:
        >>> seg = UtteranceSegmenter()
        >>> for chunk in mic_chunks:
        ...     for utt in seg.feed(chunk):
        ...         print(transcriber.transcribe(utt.audio)[0])
    """

    def __init__(
        self,
        *,
        sample_rate: int = SAMPLE_RATE,
        frame_ms: int = 20,
        end_silence_ms: int = 600,
        min_speech_ms: int = 250,
        max_utterance_s: float = 20.0,
        margin_db: float = 12.0,
        min_level_db: float = -50.0,
        onset_ms: int = 60,
        pre_roll_ms: int = 200,
        calibration_ms: int = 200,
    ) -> None:
        if end_silence_ms < frame_ms or min_speech_ms < frame_ms:
            raise ValueError("end_silence_ms and min_speech_ms must be at least one frame")
        self.sample_rate = sample_rate
        self.frame_len = SAMPLE_RATE * frame_ms // 1000
        self.frame_s = self.frame_len / SAMPLE_RATE
        self._end_frames = max(1, round(end_silence_ms / frame_ms))
        self._min_frames = max(1, round(min_speech_ms / frame_ms))
        self._max_frames = max(1, round(max_utterance_s * 1000 / frame_ms))
        self._onset_frames = max(1, round(onset_ms / frame_ms))
        self._calib_frames = max(1, round(calibration_ms / frame_ms))
        self._tail_frames = max(1, round(100 / frame_ms))
        self.margin_db = margin_db
        self.min_level_db = min_level_db
        self._buf = _FrameBuffer(self.frame_len)
        self._pre: deque[np.ndarray] = deque(maxlen=max(1, round(pre_roll_ms / frame_ms)))
        self.reset()

    def reset(self) -> None:
        """Forgets the stream: next samples start at time 0 and recalibrate the floor."""
        self._buf.clear()
        self._pre.clear()
        self._frame_no = 0
        self._calib: list[float] = []
        self.floor_db: float | None = None
        self._onset: list[np.ndarray] = []
        self._frames: list[np.ndarray] = []
        self._start_frame = 0
        self._last_voiced = 0
        self._silence = 0

    @property
    def in_speech(self) -> bool:
        """True while an utterance is open."""
        return bool(self._frames)

    @property
    def threshold_db(self) -> float:
        """Current level a frame must exceed to count as voiced."""
        floor = self.floor_db if self.floor_db is not None else self.min_level_db
        return max(floor + self.margin_db, self.min_level_db)

    def _update_floor(self, level: float) -> None:
        assert self.floor_db is not None
        if level < self.floor_db:
            self.floor_db += 0.3 * (level - self.floor_db)
        else:
            # slow rise (about 2.5 dB/s): speech is too short to drag the floor up, a new fan is not
            self.floor_db += min(level - self.floor_db, 0.05)

    def feed(self, samples: np.ndarray) -> list[Utterance]:
        """Consumes a chunk of samples; returns the utterances that ended inside it."""
        chunk = to_mono_float(samples, self.sample_rate)
        out: list[Utterance] = []
        for frame in self._buf.push(chunk):
            utt = self._step(frame)
            if utt is not None:
                out.append(utt)
        return out

    def flush(self) -> list[Utterance]:
        """Ends the stream: an open utterance long enough is returned."""
        if not self._frames:
            return []
        utt = self._close(truncated=False)
        return [utt] if utt is not None else []

    def _step(self, frame: np.ndarray) -> Utterance | None:
        level = level_db(frame)
        idx = self._frame_no
        self._frame_no += 1
        if self.floor_db is None:
            self._calib.append(level)
            self._pre.append(frame)
            if len(self._calib) >= self._calib_frames:
                self.floor_db = float(np.percentile(self._calib, 20))
            return None
        voiced = level > self.threshold_db
        if not self._frames:
            if voiced:
                self._onset.append(frame)
                if len(self._onset) >= self._onset_frames:
                    self._start_frame = idx - len(self._onset) + 1
                    self._frames = list(self._pre) + self._onset
                    self._pre.clear()
                    self._onset = []
                    self._last_voiced = idx
                    self._silence = 0
                return None
            for f in self._onset:
                self._pre.append(f)
            self._onset = []
            self._pre.append(frame)
            self._update_floor(level)
            return None
        self._frames.append(frame)
        if voiced:
            self._last_voiced = idx
            self._silence = 0
        else:
            self._silence += 1
            self._update_floor(level)
        if self._silence >= self._end_frames:
            return self._close(truncated=False)
        if idx - self._start_frame + 1 >= self._max_frames:
            return self._close(truncated=True)
        return None

    def _close(self, *, truncated: bool) -> Utterance | None:
        frames = self._frames
        self._frames = []
        voiced_span = self._last_voiced - self._start_frame + 1
        if voiced_span < self._min_frames:
            return None
        pre = len(frames) - (self._frame_no - self._start_frame)
        keep = pre + voiced_span + self._tail_frames
        audio = np.concatenate(frames[:keep])
        return Utterance(
            audio=audio,
            start_s=self._start_frame * self.frame_s,
            end_s=(self._last_voiced + 1) * self.frame_s,
            detected_s=self._frame_no * self.frame_s,
            truncated=truncated,
        )


class BargeInDetector:
    """Detects the user speaking over a robot, without triggering on the robot's own voice.

    Call :meth:`robot_started` when a robot begins to speak, then :meth:`feed` every microphone chunk
    (with the chunk of robot audio played during it, when known), and :meth:`robot_stopped` when it
    ends. Between robot turns, feeding updates the room's noise floor.

    Args:
        trigger_ms: sustained user speech needed to fire.
        margin_db: residual energy above the learned echo residual that counts as user speech.
        no_ref_margin_db: without a reference, how much louder than the robot's own level (the 90th
            percentile of the warm-up frames) the microphone must be.
        envelope_ms: window of the echo envelope the residual is judged against.
        floor_margin_db: and above the room noise floor by at least this.
        warmup_ms: at the start of robot speech, time spent learning the echo (no firing).
        max_delay_ms: longest playback-to-microphone delay searched.
        taps: FIR length of the echo model after the coarse delay.
        forget: recursive least squares forgetting factor per frame.
    """

    def __init__(
        self,
        *,
        sample_rate: int = SAMPLE_RATE,
        frame_ms: int = 20,
        trigger_ms: int = 200,
        margin_db: float = 8.0,
        no_ref_margin_db: float = 4.0,
        envelope_ms: int = 200,
        floor_margin_db: float = 12.0,
        warmup_ms: int = 300,
        max_delay_ms: int = 150,
        taps: int = 128,
        forget: float = 0.98,
    ) -> None:
        self.sample_rate = sample_rate
        self.frame_len = SAMPLE_RATE * frame_ms // 1000
        self.frame_s = self.frame_len / SAMPLE_RATE
        self._trigger_frames = max(1, round(trigger_ms / frame_ms))
        self._warm_frames = max(2, round(warmup_ms / frame_ms))
        self.max_delay = SAMPLE_RATE * max_delay_ms // 1000
        self.taps = taps
        self.forget = forget
        self.margin_db = margin_db
        self.no_ref_margin_db = no_ref_margin_db
        self._env_frames = max(1, round(envelope_ms / frame_ms))
        self.floor_margin_db = floor_margin_db
        self.floor_db = -60.0
        self._mic_buf = _FrameBuffer(self.frame_len)
        self._ref_buf = _FrameBuffer(self.frame_len)
        self._hist = self.max_delay + taps + self.frame_len
        self.speaking = False
        self.triggered_s: float | None = None
        self._reset_echo()

    def _reset_echo(self) -> None:
        self._ref_hist = np.zeros(self._hist, dtype=np.float64)
        self._mic_win: deque[np.ndarray] = deque(maxlen=max(self._warm_frames, 50))
        self._ref_win: deque[np.ndarray] = deque(maxlen=max(self._warm_frames, 50))
        self._warm: list[tuple[np.ndarray, np.ndarray]] = []
        self._has_ref = False
        self.delay: int | None = None
        self._R = np.zeros((self.taps, self.taps))
        self._p = np.zeros(self.taps)
        self._h = np.zeros(self.taps)
        self.erle_db: float | None = None
        self._echo_env: deque[float] = deque(maxlen=self._env_frames)
        self.robot_level_db: float | None = None
        self._frames_in = 0
        self._active = 0
        self._since_delay = 0

    def robot_started(self) -> None:
        """A robot begins speaking: learn its echo afresh."""
        self._mic_buf.clear()
        self._ref_buf.clear()
        self._reset_echo()
        self.speaking = True
        self.triggered_s = None

    def robot_stopped(self) -> None:
        """The robot finished or was stopped."""
        self.speaking = False

    # -- echo model -------------------------------------------------------------------------

    def _regressors(self, ref_hist: np.ndarray, delay: int) -> np.ndarray:
        """Rows n of the frame: ref[n - delay - k] for k in 0..taps-1 (ref_hist ends at the frame's end)."""
        n = self.frame_len
        end = ref_hist.size - delay
        seg = ref_hist[end - n - self.taps + 1 : end]
        win = np.lib.stride_tricks.sliding_window_view(seg, self.taps)
        return win[:, ::-1]

    def _estimate_delay(self) -> int:
        mic = np.concatenate(self._mic_win)
        ref = np.concatenate(self._ref_win)
        size = 1 << int(np.ceil(np.log2(mic.size + ref.size)))
        spec = np.fft.rfft(mic, size) * np.conj(np.fft.rfft(ref, size))
        # phase transform: sharp peak even for coloured speech and reverberant paths
        corr = np.fft.irfft(spec / np.maximum(np.abs(spec), 1e-12), size)
        lags = corr[: self.max_delay + 1]
        # the FIR starts a little before the peak so early reflections fit inside it
        return max(0, int(np.argmax(lags)) - self.taps // 8)

    def _adapt(self, x: np.ndarray, mic: np.ndarray) -> None:
        self._R = self.forget * self._R + x.T @ x
        self._p = self.forget * self._p + x.T @ mic
        reg = 1e-3 * (np.trace(self._R) / self.taps + 1e-9)
        self._h = np.linalg.solve(self._R + reg * np.eye(self.taps), self._p)

    # -- streaming --------------------------------------------------------------------------

    def feed(self, mic: np.ndarray, reference: np.ndarray | None = None) -> bool:
        """Consumes a microphone chunk (and the robot audio played meanwhile, same length).

        Returns:
            True when barge-in has fired during this robot turn (it stays True until the next
            :meth:`robot_started`).
        """
        mic_frames = self._mic_buf.push(to_mono_float(mic, self.sample_rate))
        ref_frames: Sequence[np.ndarray | None]
        if reference is not None:
            ref_frames = self._ref_buf.push(to_mono_float(reference, self.sample_rate))
            if len(ref_frames) != len(mic_frames):
                raise ValueError("reference chunks must have the same length as the microphone chunks")
            self._has_ref = True
        else:
            ref_frames = [None] * len(mic_frames)
        with _blas_single_thread():
            for m, r in zip(mic_frames, ref_frames, strict=True):
                self._step(m.astype(np.float64), None if r is None else r.astype(np.float64))
        return self.triggered_s is not None

    def _step(self, mic: np.ndarray, ref: np.ndarray | None) -> None:
        level = level_db(mic)
        if not self.speaking:
            # between robot turns the microphone hears only the room (or the user): track its floor
            self.floor_db += 0.3 * (level - self.floor_db) if level < self.floor_db else 0.02
            return
        self._frames_in += 1
        ref = np.zeros(self.frame_len) if ref is None else ref
        self._ref_hist = np.concatenate([self._ref_hist[self.frame_len :], ref])
        if self._frames_in <= self._warm_frames:
            self._warmup(mic, ref, level)
            return
        if self._has_ref and self.delay is not None:
            x = self._regressors(self._ref_hist, self.delay)
            echo = x @ self._h
            residual_db = level_db(mic - echo)
            self._echo_env.append(level_db(echo))
            # the reverb tail outlives each syllable, so the residual follows the echo's recent peak,
            # not its current level: judge against the envelope over the last ~200 ms
            env_db = max(self._echo_env)
            expected = max(self.floor_db, env_db - (self.erle_db or 0.0))
            user = (
                residual_db > expected + self.margin_db and residual_db > self.floor_db + self.floor_margin_db
            )
            if not user:
                self._adapt(x, mic)
                if env_db > self.floor_db + self.floor_margin_db:
                    erle = env_db - residual_db
                    self.erle_db = (
                        erle if self.erle_db is None else self.erle_db + 0.05 * (erle - self.erle_db)
                    )
                self._mic_win.append(mic)
                self._ref_win.append(self._ref_hist[-self.frame_len :].copy())
                self._since_delay += 1
                if self._since_delay >= 50:
                    self.delay = self._estimate_delay()
                    self._since_delay = 0
        else:
            robot = self.robot_level_db if self.robot_level_db is not None else self.floor_db
            user = level > robot + self.no_ref_margin_db and level > self.floor_db + self.floor_margin_db
        self._active = self._active + 1 if user else max(0, self._active - 1)
        if self._active >= self._trigger_frames and self.triggered_s is None:
            self.triggered_s = self._frames_in * self.frame_s

    def _warmup(self, mic: np.ndarray, ref: np.ndarray, level: float) -> None:
        self._warm.append((mic, self._ref_hist.copy()))
        self._mic_win.append(mic)
        self._ref_win.append(ref)
        if self._frames_in < self._warm_frames:
            return
        levels = [level_db(m) for m, _ in self._warm]
        # the robot's loud syllables, not its pauses, set the no-reference bar
        self.robot_level_db = float(np.percentile(levels, 90))
        if not self._has_ref:
            return
        self.delay = self._estimate_delay()
        rows = [(self._regressors(h, self.delay), m) for m, h in self._warm]
        for x, m in rows:
            self._adapt(x, m)
        erles = []
        env: deque[float] = deque(maxlen=self._env_frames)
        for x, m in rows:
            echo = x @ self._h
            env.append(level_db(echo))
            if max(env) > self.floor_db + self.floor_margin_db:
                erles.append(max(env) - level_db(m - echo))
        self.erle_db = float(np.median(erles)) if erles else 0.0
        self._echo_env = env
        self._warm = []
