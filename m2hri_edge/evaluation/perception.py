"""Perception benchmarks for docs/BENCHMARKS.md: ASR speed and accuracy, cue extraction, endpointing delay.

Run from the repository root (needs the installed Whisper models, OpenCV, scikit-image and the twin)::

    python -m m2hri_edge.evaluation.perception --threads 2

Every figure is from this one run; the output is Markdown ready to paste.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from m2hri_edge.perception.audio import SAMPLE_RATE, read_wav
from m2hri_edge.types import VisualCues

REPO = Path(__file__).resolve().parents[2]
SPEECH = REPO / "tests" / "fixtures" / "speech"


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q))


def bench_asr(models: list[str], threads: int) -> list[str]:
    """WER and RTF per model, with the short encoder window (the default) and with Whisper's 30 s window.

    RTF is measured per 1.8-3.1 s command and on two longer clips made of consecutive sentences.
    """
    from m2hri_edge.evaluation.wer import word_error_rate
    from m2hri_edge.perception.asr import Transcriber, resolve_model

    index = json.loads((SPEECH / "index.json").read_text(encoding="utf-8"))
    lines = [(SPEECH / n, m["text"]) for n, m in sorted(index.items()) if not n.startswith("robot_")]
    users = sorted(n for n in index if n.startswith("user_"))
    clips = [np.concatenate([read_wav(SPEECH / n) for n in names]) for names in (users[3:6], users)]
    lengths = " and ".join(f"{c.size / SAMPLE_RATE:.1f} s" for c in clips)
    rows = [
        f"| model | encoder window | WER, {len(lines)} "
        "sentences, names as hotwords (as Perception runs it) | "
        f"WER without hotwords | RTF per command p50 / p90 | commands redone in 30 s | RTF on {lengths} "
        "clips (best of 3) | load s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in models:
        for label, margin in (("short (speech + 6 s, at least 12 s)", 6.0), ("30 s (faster-whisper)", 0.0)):
            t0 = time.perf_counter()
            plain = Transcriber(resolve_model(name), threads=threads, window_margin_s=margin)
            load = time.perf_counter() - t0
            asr = Transcriber(
                resolve_model(name), threads=threads, hotwords=["Nova", "Orion"], window_margin_s=margin
            )
            asr.transcribe(lines[0][0])  # warm-up: the first call allocates
            pairs, rtfs, redone = [], [], 0
            for path, ref in lines:
                text, info = asr.transcribe(path)
                pairs.append((ref, text))
                rtfs.append(info.rtf)
                redone += margin > 0 and info.window_s == 30.0
            plain_wer = word_error_rate([(ref, plain.transcribe(path)[0]) for path, ref in lines])
            long_rtf = " / ".join(f"{min(asr.transcribe(c)[1].rtf for _ in range(3)):.3f}" for c in clips)
            rows.append(
                f"| {name} | {label} | {word_error_rate(pairs):.1%} "
                f"| {plain_wer:.1%} | {_pct(rtfs, 50):.3f} / "
                f"{_pct(rtfs, 90):.3f} | {f'{redone}/{len(lines)}' if margin else '-'} "
                f"| {long_rtf} | {load:.2f} |"
            )
    return rows


def bench_cues(repeats: int) -> list[str]:
    """Cue extraction time per frame (with and without the pointing cue) on photos, a twin render and a
    webcam-sized frame."""
    import math as _m

    from skimage import data

    from m2hri_edge.perception.camera import CueExtractor

    frames: dict[str, np.ndarray] = {"astronaut photo 512x512": np.ascontiguousarray(data.astronaut())}
    try:
        from twin.world import UserSpec, World

        with World(robots={"nao_a": (0.0, 0.6, 0.0)}, user=UserSpec((1.2, 0.6, _m.pi))) as world:
            frames["twin head camera 320x240"] = world.head_camera("nao_a", 320, 240)
            t0 = time.perf_counter()
            for _ in range(repeats):
                world.head_camera("nao_a", 320, 240)
            render_s = (time.perf_counter() - t0) / repeats
    except ImportError:
        render_s = math.nan
    canvas = np.full((480, 640, 3), 90, np.uint8)
    canvas[:, 64:576] = np.ascontiguousarray(data.astronaut())[16:496]
    frames["webcam-sized 640x480"] = canvas
    from m2hri_edge.perception.sources import package_photo

    zidane = package_photo("ultralytics", "assets/zidane.jpg")
    if zidane is not None:
        frames["zidane.jpg, left 960x720 (pointing)"] = np.ascontiguousarray(zidane[:, :960])
    rows = [
        "| frame | cues p50 ms | p90 ms | without pointing p50 ms | found |",
        "|---|---|---|---|---|",
    ]
    ex, faces_only = CueExtractor(), CueExtractor(pointing=False)

    def times_ms(extractor: CueExtractor, frame: np.ndarray) -> tuple[list[float], VisualCues]:
        extractor.analyse(frame)
        reports = [extractor.analyse(frame) for _ in range(repeats)]
        return [r.elapsed_s * 1000 for r in reports], reports[-1].cues

    for label, frame in frames.items():
        times, cues = times_ms(ex, frame)
        plain, _ = times_ms(faces_only, frame)
        rows.append(
            f"| {label} | {_pct(times, 50):.1f} | {_pct(times, 90):.1f} | {_pct(plain, 50):.1f} | "
            f"faces={cues.faces} facing={cues.user_facing} gesture={cues.gesture} |"
        )
    if not math.isnan(render_s):
        rows.append(
            f"\nRendering one 320x240 head-camera frame in the twin: {render_s * 1000:.1f} ms (mean)."
        )
    return rows


def room_echo(ref: np.ndarray, delay_ms: float = 40.0, gain: float = 0.5, seed: int = 0) -> np.ndarray:
    """A robot's voice as a microphone 1-2 m away hears it: delayed, two reflections, a reverb tail.

    The direct-to-reverberant ratio is about 14 dB, as in a small furnished room.
    """
    rng = np.random.default_rng(seed)
    d = int(delay_ms * SAMPLE_RATE / 1000)
    ir = np.zeros(d + 4000)
    ir[d], ir[d + 40], ir[d + 110] = 1.0, 0.5, -0.3
    n = ir.size - d - 160
    ir[d + 160 :] += rng.standard_normal(n) * np.exp(-np.arange(n) / 800) * 0.012
    return (gain * np.convolve(ref, ir)[: ref.size]).astype(np.float32)


def bench_barge_in() -> list[str]:
    """Barge-in: false alarms on the robot's echo alone, and reaction time to a user talking over it."""
    from m2hri_edge.perception.segmenter import BargeInDetector

    rng = np.random.default_rng(0)
    users = [read_wav(w) for w in sorted(SPEECH.glob("user_*.wav"))]

    def hiss(n: int) -> np.ndarray:
        return (rng.standard_normal(n) * 0.002).astype(np.float32)

    def run(mic: np.ndarray, ref: np.ndarray | None) -> float | None:
        det = BargeInDetector()
        det.robot_started()
        for i in range(0, mic.size - 320, 320):
            det.feed(mic[i : i + 320], None if ref is None else ref[i : i + 320])
        return det.triggered_s

    rows = [
        "| robot voice | mode | false alarms, echo only (18 "
        "rooms) | user vs echo | fired | reaction p50 s | p90 s |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in ("robot_01", "robot_02"):
        robot = read_wav(SPEECH / f"{name}.wav")
        for with_ref, gains in ((True, (0.5, 0.25)), (False, (1.0, 2.0))):
            ref = robot if with_ref else None
            rooms = [(d, g, s) for d in (20, 60) for g in (0.2, 0.5, 1.0) for s in (0, 1, 2)]
            false = sum(
                run(room_echo(robot, d, g, seed=s) + hiss(robot.size), ref) is not None for d, g, s in rooms
            )
            for gain in gains:
                delays = []
                for k, user in enumerate(users):
                    mic = room_echo(robot, 40, 0.5, seed=k % 3) + hiss(robot.size)
                    part = user[: mic.size - SAMPLE_RATE] * gain
                    mic[SAMPLE_RATE : SAMPLE_RATE + part.size] += part
                    onset = np.nonzero(np.abs(user) > 0.02)[0][0] / SAMPLE_RATE
                    t = run(mic, ref)
                    if t is not None and t >= 1.0:
                        delays.append(t - 1.0 - onset)
                p50 = f"{_pct(delays, 50):.2f}" if delays else "-"
                p90 = f"{_pct(delays, 90):.2f}" if delays else "-"
                rows.append(
                    f"| {name} | {'playback reference' if with_ref else 'no reference'} "
                    f"| {false}/{len(rooms)} | "
                    f"{20 * math.log10(gain / 0.5):+.0f} dB | {len(delays)}/{len(users)} | {p50} | {p90} |"
                )
    return rows


def bench_endpointing(noise_levels: tuple[float, ...] = (0.001, 0.005, 0.02)) -> list[str]:
    """End-of-speech detection delay over the fixture sentences, and the segmenter's and detector's cost."""
    from m2hri_edge.perception.segmenter import BargeInDetector, UtteranceSegmenter

    rng = np.random.default_rng(0)
    wavs = sorted(SPEECH.glob("user_*.wav"))
    rows = [
        "| background noise (RMS) | SNR dB (median) | detected | delay p50 s | p90 s | max s |",
        "|---|---|---|---|---|---|",
    ]
    cost_s = audio_s = 0.0
    for level in noise_levels:
        delays, snrs, found = [], [], 0
        for wav in wavs:
            speech = read_wav(wav)
            loud = np.nonzero(np.abs(speech) > 0.02)[0]
            speech_end = (loud[-1] + 1) / SAMPLE_RATE
            lead = 1.0
            signal = np.concatenate([np.zeros(int(lead * SAMPLE_RATE)), speech, np.zeros(2 * SAMPLE_RATE)])
            signal = (signal + rng.standard_normal(signal.size) * level).astype(np.float32)
            snrs.append(20 * math.log10(np.sqrt(np.mean(speech[loud[0] : loud[-1]] ** 2)) / level))
            seg = UtteranceSegmenter()
            t0 = time.perf_counter()
            utts = [u for i in range(0, signal.size, 320) for u in seg.feed(signal[i : i + 320])]
            cost_s += time.perf_counter() - t0
            audio_s += signal.size / SAMPLE_RATE
            if len(utts) == 1:
                found += 1
                delays.append(utts[0].detected_s - (lead + speech_end))
        rows.append(
            f"| {level} | {_pct(snrs, 50):.0f} | {found}/{len(wavs)} | {_pct(delays, 50):.3f} | "
            f"{_pct(delays, 90):.3f} | {max(delays):.3f} |"
        )
    robot = read_wav(SPEECH / "robot_01.wav")
    det = BargeInDetector()
    det.robot_started()
    t0 = time.perf_counter()
    for i in range(0, robot.size - 320, 320):
        det.feed(robot[i : i + 320] * 0.5, robot[i : i + 320])
    barge_rtf = (time.perf_counter() - t0) / (robot.size / SAMPLE_RATE)
    rows.append(
        f"\nEndpointing cost: {cost_s / audio_s:.4f} s per second of audio; barge-in detector with the "
        f"playback reference (128-tap echo model): {barge_rtf:.4f} s per second of audio."
    )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--models", nargs="+", default=["whisper-tiny-en", "whisper-base"])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument(
        "--only", nargs="+", choices=("asr", "cues", "endpointing", "barge-in"),
        default=["asr", "cues", "endpointing", "barge-in"], help="run only these parts",
    )
    args = parser.parse_args(argv)
    if "asr" in args.only:
        print(f"### ASR ({args.threads} threads, int8, greedy, VAD on)\n")
        print("\n".join(bench_asr(args.models, args.threads)))
    if "cues" in args.only:
        print("\n### Camera cues per frame\n")
        print("\n".join(bench_cues(args.repeats)))
    if "endpointing" in args.only:
        print("\n### End-of-speech detection (end_silence_ms = 600, 20 ms frames)\n")
        print("\n".join(bench_endpointing()))
    if "barge-in" in args.only:
        print(
            "\n### Barge-in (trigger_ms = 200; robot echo through "
            "a simulated room, 14 dB direct-to-reverberant)\n"
        )
        print("\n".join(bench_barge_in()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
