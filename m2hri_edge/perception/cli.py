"""Perception subcommands: ``m2hri transcribe``, ``m2hri cues``, ``m2hri listen``.

Handlers import the model stacks themselves, so ``m2hri --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def _hotwords(args: argparse.Namespace) -> list[str]:
    """Names to favour: ``--hotword`` values, plus the robots and enrolled users of ``--config``."""
    words = list(getattr(args, "hotword", None) or [])
    if args.config:
        from m2hri_edge.config import load_config

        cfg = load_config(args.config)
        if cfg.perception.asr_hotwords:
            words += [n for a in cfg.agents for n in (a.name, *a.aliases)] + list(cfg.perception.users)
    return list(dict.fromkeys(words))


def _perception_config(args: argparse.Namespace) -> Any:
    from m2hri_edge.config import PerceptionConfig, load_config

    pcfg = load_config(args.config).perception if args.config else PerceptionConfig()
    changes = {}
    if getattr(args, "model", None):
        changes["asr_model"] = args.model
    if getattr(args, "threads", None):
        changes["asr_threads"] = args.threads
    if changes:
        import dataclasses

        pcfg = dataclasses.replace(pcfg, **changes)
    return pcfg


def _transcribe(args: argparse.Namespace) -> int:
    from m2hri_edge.config import ConfigError
    from m2hri_edge.perception.asr import ASRError, Transcriber
    from m2hri_edge.perception.audio import AudioError

    try:
        asr = Transcriber.from_config(_perception_config(args), hotwords=_hotwords(args))
        results = [(path, *asr.transcribe(path)) for path in args.files]
    except (ConfigError, ASRError, AudioError) as exc:
        print(f"m2hri transcribe: {exc}", file=sys.stderr)
        return 2
    for path, text, info in results:
        if args.json:
            print(json.dumps({"file": str(path), "text": text, **info.to_dict(), "rtf": round(info.rtf, 4)}))
        else:
            print(text)
            print(
                f"{path}: {info.duration_s:.2f} s audio, {info.speech_s:.2f} s speech, "
                f"decoded in {info.elapsed_s:.2f} s (RTF {info.rtf:.2f}), "
                f"{len(info.rejected)} of {len(info.segments)} segments rejected",
                file=sys.stderr,
            )
    return 0


def _cues(args: argparse.Namespace) -> int:
    import numpy as np

    from m2hri_edge.perception.camera import CueExtractor, FrameError
    from m2hri_edge.perception.sources import SourceError, load_frames

    pcfg = _perception_config(args)
    try:
        extractor = CueExtractor(min_face_px=pcfg.min_face_px)
        frames = [load_frames(p) for p in args.files]
        clip = frames[0] if len(frames) == 1 else np.stack(frames)
        report = extractor.analyse(clip)
    except (ImportError, SourceError, FrameError, ValueError) as exc:
        # ValueError: images of different sizes given as one clip
        print(f"m2hri cues: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(report.to_dict()) if args.json else (report.cues.describe() or "nothing seen"))
    return 0


def _listen(args: argparse.Namespace) -> int:
    from m2hri_edge.perception.asr import ASRError, Transcriber
    from m2hri_edge.perception.microphone import (
        Microphone,
        MicrophoneError,
        segmenter_from_config,
        utterances,
    )

    pcfg = _perception_config(args)
    try:
        asr = Transcriber.from_config(pcfg, hotwords=_hotwords(args))
        mic = Microphone(pcfg.mic_device or None)
        print("listening; Ctrl-C to stop", file=sys.stderr)
        for n, utt in enumerate(
            utterances(mic.chunks(), segmenter_from_config(pcfg), timeout_s=args.seconds)
        ):
            text, info = asr.transcribe(utt.audio)
            print(text, flush=True)
            print(
                f"  [{utt.start_s:.2f}-{utt.end_s:.2f} s, end detected after {utt.end_delay_s:.2f} s]",
                file=sys.stderr,
            )
            if args.count and n + 1 >= args.count:
                break
    except (ASRError, MicrophoneError) as exc:
        print(f"m2hri listen: {exc}", file=sys.stderr)
        return 2
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds the perception subcommands to the ``m2hri`` parser."""
    p = subparsers.add_parser("transcribe", help="print what the speech recognizer hears in WAV files")
    p.add_argument("files", nargs="+", metavar="FILE.wav", help="audio files (WAV; other formats via av)")
    p.add_argument("--model", help="ASR model: a manifest name or a folder (default: perception.asr_model)")
    p.add_argument("--config", help="a config TOML whose [perception] section to use")
    p.add_argument("--threads", type=int, help="CPU threads for decoding")
    p.add_argument(
        "--hotword", action="append", help="a name to favour (repeatable); --config adds the robots'"
    )
    p.add_argument("--json", action="store_true", help="one JSON object per file with segments and timing")
    p.set_defaults(func=_transcribe)

    c = subparsers.add_parser("cues", help="print the camera cues in an image, a video, or images as a clip")
    c.add_argument(
        "files", nargs="+", metavar="IMAGE_OR_VIDEO", help="PNG/JPEG frames oldest first, or one video"
    )
    c.add_argument("--config", help="a config TOML whose [perception] section to use")
    c.add_argument("--json", action="store_true", help="the full report as JSON")
    c.set_defaults(func=_cues)

    mic = subparsers.add_parser("listen", help="transcribe utterances from the microphone until Ctrl-C")
    mic.add_argument("--config", help="a config TOML whose [perception] section to use")
    mic.add_argument("--model", help="ASR model: a manifest name or a folder")
    mic.add_argument("--threads", type=int, help="CPU threads for decoding")
    mic.add_argument("--hotword", action="append", help="a name to favour (repeatable)")
    mic.add_argument("--seconds", type=float, help="stop after this long")
    mic.add_argument("--count", type=int, default=0, help="stop after this many utterances")
    mic.set_defaults(func=_listen)
