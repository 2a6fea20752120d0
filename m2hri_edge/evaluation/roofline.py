"""``m2hri bench roofline``: generation speed set against the memory-bandwidth limit of this machine.

Generating one token reads every weight matrix once (the token embedding table is only gathered:
one row per token), so on a CPU decode speed is bounded by memory bandwidth / bytes read per token.
One run measures both sides: the machine's streaming read bandwidth (numpy, over a buffer far
larger than the last-level cache, with as many threads as llama.cpp uses) and llama.cpp's decode
speed on a prompt already in the KV cache, for each model asked for, and reports their ratio. The
variants (threads, flash attention, mlock) show where the time goes when the ratio is low.
"""

from __future__ import annotations

import argparse
import os
import platform
import struct
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

GiB = 1 << 30

# ggml tensor types: (elements per block, bytes per block); ggml.h / ggml.c type_traits
_GGML_BLOCKS: dict[int, tuple[str, int, int]] = {
    0: ("F32", 1, 4),
    1: ("F16", 1, 2),
    2: ("Q4_0", 32, 18),
    3: ("Q4_1", 32, 20),
    6: ("Q5_0", 32, 22),
    7: ("Q5_1", 32, 24),
    8: ("Q8_0", 32, 34),
    9: ("Q8_1", 32, 36),
    10: ("Q2_K", 256, 84),
    11: ("Q3_K", 256, 110),
    12: ("Q4_K", 256, 144),
    13: ("Q5_K", 256, 176),
    14: ("Q6_K", 256, 210),
    15: ("Q8_K", 256, 292),
    30: ("BF16", 1, 2),
}
# GGUF metadata value types -> struct format of a scalar (8 = string, 9 = array)
_GGUF_SCALARS = {
    0: "<B",
    1: "<b",
    2: "<H",
    3: "<h",
    4: "<I",
    5: "<i",
    6: "<f",
    7: "<?",
    10: "<Q",
    11: "<q",
    12: "<d",
}


class GGUFError(ValueError):
    """A file is not a GGUF model this reader understands; the message names the file."""


@dataclass(frozen=True)
class Tensor:
    name: str
    type_name: str
    n_elements: int
    n_bytes: int


@dataclass(frozen=True)
class GGUFModel:
    """What the roofline needs from a GGUF file: its tensors and the scalar metadata."""

    path: Path
    tensors: tuple[Tensor, ...]
    metadata: dict[str, Any]
    # where the tensor data starts in the file (after the header, aligned)
    data_offset: int = 0

    def tensor(self, name: str) -> Tensor | None:
        return next((t for t in self.tensors if t.name == name), None)

    def streamed_bytes(self) -> int:
        """Weight bytes read per generated token.

        Every tensor is read once, except the token embedding table, of which a token gathers one
        row. Models with tied embeddings (Qwen2.5 0.5B/1.5B, SmolLM2) have no ``output.weight``:
        the output projection multiplies by the embedding table, so then it is read in full after all.
        """
        embed = self.tensor("token_embd.weight")
        total = sum(t.n_bytes for t in self.tensors)
        if embed is None or self.tensor("output.weight") is None:
            return total
        return total - embed.n_bytes

    def kv_bytes_per_position(self) -> int:
        """KV-cache bytes attention reads per cached position per token (f16 K and V, every layer)."""
        arch = self.metadata.get("general.architecture", "")
        layers = int(self.metadata.get(f"{arch}.block_count", 0))
        heads = int(self.metadata.get(f"{arch}.attention.head_count", 1))
        kv_heads = int(self.metadata.get(f"{arch}.attention.head_count_kv", heads))
        width = int(self.metadata.get(f"{arch}.embedding_length", 0))
        return 2 * layers * kv_heads * (width // max(heads, 1)) * 2

    def bytes_by_type(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for t in self.tensors:
            out[t.type_name] = out.get(t.type_name, 0) + t.n_bytes
        return out


def _read(f: BinaryIO, fmt: str, where: Path) -> Any:
    size = struct.calcsize(fmt)
    raw = f.read(size)
    if len(raw) != size:
        raise GGUFError(f"{where}: truncated GGUF header")
    return struct.unpack(fmt, raw)[0]


def _read_string(f: BinaryIO, where: Path) -> str:
    n = _read(f, "<Q", where)
    if n > 1 << 24:
        raise GGUFError(f"{where}: a GGUF string of {n} bytes; the header is damaged")
    return f.read(n).decode("utf-8", errors="replace")


def _read_value(f: BinaryIO, vtype: int, where: Path) -> Any:
    """One metadata value; arrays (the tokenizer's vocabulary) are skipped and read as None."""
    if vtype in _GGUF_SCALARS:
        return _read(f, _GGUF_SCALARS[vtype], where)
    if vtype == 8:
        return _read_string(f, where)
    if vtype == 9:
        item_type, n = _read(f, "<I", where), _read(f, "<Q", where)
        if item_type in _GGUF_SCALARS:
            f.seek(n * struct.calcsize(_GGUF_SCALARS[item_type]), os.SEEK_CUR)
        else:
            for _ in range(n):
                _read_value(f, item_type, where)
        return None
    raise GGUFError(f"{where}: unknown GGUF metadata type {vtype}")


def read_gguf(path: str | Path) -> GGUFModel:
    """Reads the header of a GGUF (version 2 or 3) file: tensor names, types, sizes, scalar metadata."""
    where = Path(path)
    with where.open("rb") as f:
        if f.read(4) != b"GGUF":
            raise GGUFError(f"{where}: not a GGUF file (no GGUF magic)")
        version = _read(f, "<I", where)
        if version not in (2, 3):
            raise GGUFError(f"{where}: GGUF version {version}; this reader knows versions 2 and 3")
        n_tensors, n_kv = _read(f, "<Q", where), _read(f, "<Q", where)
        metadata: dict[str, Any] = {}
        for _ in range(n_kv):
            key = _read_string(f, where)
            value = _read_value(f, _read(f, "<I", where), where)
            if value is not None:
                metadata[key] = value
        tensors = []
        for _ in range(n_tensors):
            name = _read_string(f, where)
            dims = [_read(f, "<Q", where) for _ in range(_read(f, "<I", where))]
            ggml_type = _read(f, "<I", where)
            _read(f, "<Q", where)  # offset in the data section
            if ggml_type not in _GGML_BLOCKS:
                raise GGUFError(
                    f"{where}: tensor {name} has ggml type {ggml_type}, which this reader does not size"
                )
            type_name, block, block_bytes = _GGML_BLOCKS[ggml_type]
            n = int(np.prod(dims, dtype=np.int64))
            tensors.append(Tensor(name, type_name, n, n // block * block_bytes))
        alignment = int(metadata.get("general.alignment", 32))
        data_offset = -(-f.tell() // alignment) * alignment
    return GGUFModel(where, tuple(tensors), metadata, data_offset)


# -- memory bandwidth ---------------------------------------------------------------------------


def _read_chunk(view: np.ndarray) -> int:
    # numpy's SIMD max of uint64 runs at ~90 GB/s on data in L2 here, several times what memory
    # delivers, so the loop waits on memory (a float sum, pairwise, runs at 3 GB/s and would measure
    # itself); numpy releases the GIL inside it, so threads read their chunks in parallel
    return int(view.max())


def read_bandwidth(buffer: np.ndarray, *, threads: int, repeats: int) -> list[float]:
    """GB/s of ``repeats`` full streaming reads of ``buffer`` split among ``threads`` threads."""
    chunks = np.array_split(buffer, threads)
    rates = []
    with ThreadPoolExecutor(threads) as pool:
        for _ in range(repeats):
            start = time.perf_counter()
            list(pool.map(_read_chunk, chunks))
            rates.append(buffer.nbytes / (time.perf_counter() - start) / 1e9)
    return rates


def bandwidth_report(buffer_bytes: int, *, threads: int, repeats: int) -> dict[str, Any]:
    """Best and median read bandwidth for 1 and ``threads`` threads over one buffer."""
    buffer = np.ones(buffer_bytes // 8, dtype=np.uint64)  # written once, so every page is resident
    out: dict[str, Any] = {"buffer_bytes": int(buffer.nbytes), "repeats": repeats}
    for n in sorted({1, threads}):
        rates = read_bandwidth(buffer, threads=n, repeats=repeats)
        out[f"threads_{n}"] = {"best_GBps": max(rates), "median_GBps": float(np.median(rates)),
                               "all_GBps": [round(r, 2) for r in rates]}
    return out


def cache_curve(sizes: list[int], *, threads: int) -> dict[str, float]:
    """Median read GB/s by buffer size: where the caches end and memory begins."""
    return {f"{size >> 20}MiB": float(np.median(read_bandwidth(np.ones(size // 8, dtype=np.uint64),
                                                               threads=threads, repeats=5)))
            for size in sizes}


# -- decode speed ---------------------------------------------------------------------------------


def decode_speed(
    model_path: Path, *, n_threads: int, prompt_tokens: int, gen_tokens: int, n_batch: int = 256,
    flash_attn: bool = False, use_mlock: bool = False, use_mmap: bool = True,
) -> dict[str, Any]:
    """llama.cpp's decode speed on a cached prompt: only the one-token evaluations are timed.

    The prompt is evaluated first (prompt processing is compute-bound and not what the roofline
    bounds); then each generated token is fed back alone, as generation does, greedy.
    """
    from m2hri_edge.cpu_features import ensure_build_fits

    ensure_build_fits()
    from llama_cpp import Llama

    llm = Llama(
        model_path=str(model_path), n_ctx=prompt_tokens + gen_tokens + 8, n_threads=n_threads,
        n_threads_batch=n_threads, n_batch=n_batch, flash_attn=flash_attn, use_mlock=use_mlock,
        use_mmap=use_mmap, logits_all=False, verbose=False,
    )
    try:
        text = " ".join(f"item {i} is {'red' if i % 3 else 'blue'}," for i in range(prompt_tokens))
        tokens = llm.tokenize(text.encode(), add_bos=True)[:prompt_tokens]
        start = time.perf_counter()
        llm.eval(tokens)
        prompt_s = time.perf_counter() - start
        step_s = []
        n_vocab = llm.n_vocab()
        for _ in range(gen_tokens):
            # with logits_all=False llama-cpp-python keeps no scores; the context holds the last row
            logits = llm._ctx.get_logits()  # type: ignore[no-untyped-call]  # untyped in llama-cpp-python
            token = int(np.argmax(np.ctypeslib.as_array(logits, shape=(n_vocab,))))
            start = time.perf_counter()
            llm.eval([token])
            step_s.append(time.perf_counter() - start)
    finally:
        llm.close()
    steps = np.asarray(step_s)
    return {
        "n_threads": n_threads, "flash_attn": flash_attn, "use_mlock": use_mlock, "use_mmap": use_mmap,
        "n_batch": n_batch, "prompt_tokens": len(tokens), "gen_tokens": gen_tokens,
        "prompt_tok_s": len(tokens) / prompt_s,
        # the median step is the steady state; the mean includes the first steps' page faults
        "gen_tok_s": 1.0 / float(np.median(steps)), "gen_tok_s_mean": gen_tokens / float(steps.sum()),
        "step_ms_p50": float(np.median(steps) * 1e3), "step_ms_p95": float(np.percentile(steps, 95) * 1e3),
    }


# -- the report ----------------------------------------------------------------------------------


def machine() -> dict[str, Any]:
    """CPU model, usable cores, RAM and last-level cache, as the OS reports them."""
    cpu = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        cpu = next((line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines()
                    if line.startswith("model name")), cpu)
    ram = 0
    meminfo = Path("/proc/meminfo")
    if meminfo.is_file():
        ram = next((int(line.split()[1]) << 10 for line in meminfo.read_text().splitlines()
                    if line.startswith("MemTotal")), 0)
    return {
        "cpu": cpu,
        "cores": len(os.sched_getaffinity(0)),
        "ram_bytes": ram,
        "llc_bytes": last_level_cache_bytes(),
        "python": platform.python_version(),
        "os": platform.platform(),
    }


def last_level_cache_bytes() -> int:
    """Size of the largest cache sysfs lists for CPU 0 (0 when it lists none)."""
    sizes = []
    for entry in Path("/sys/devices/system/cpu/cpu0/cache").glob("index*/size"):
        text = entry.read_text().strip()
        scale = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}.get(text[-1:], 1)
        sizes.append(int(text.rstrip("KMG")) * scale)
    return max(sizes, default=0)


def model_figures(
    gguf: GGUFModel, bandwidth_GBps: float, decode: dict[str, Any], context_positions: int
) -> dict[str, Any]:
    """Bytes per token, the roofline it implies and how close decode came to it."""
    weights = gguf.streamed_bytes()
    kv = gguf.kv_bytes_per_position() * context_positions
    per_token = weights + kv
    roofline = bandwidth_GBps * 1e9 / per_token
    return {
        "weights_streamed_bytes": weights, "kv_cache_bytes_read": kv, "bytes_per_token": per_token,
        "roofline_tok_s": roofline, "gen_tok_s": decode["gen_tok_s"], "ratio": decode["gen_tok_s"] / roofline,
        "effective_GBps": decode["gen_tok_s"] * per_token / 1e9,
    }


def run_roofline(args: argparse.Namespace) -> dict[str, Any]:
    from m2hri_edge.config import load_config
    from m2hri_edge.models import resolve

    cfg = load_config(args.config)
    names = args.model or [cfg.llm.model]
    threads = args.threads or cfg.llm.n_threads
    info = machine()
    from llama_cpp import llama_print_system_info

    # the SIMD kernels llama.cpp was built with decide how much compute a token's dequantization takes
    info["llama_cpp_system_info"] = llama_print_system_info().decode().strip()
    buffer_bytes = args.buffer_mb << 20 if args.buffer_mb else max(4 * GiB, 8 * info["llc_bytes"])
    print(f"bandwidth: {buffer_bytes >> 20} MiB buffer, {args.repeats} reads", file=sys.stderr)
    bandwidth = bandwidth_report(buffer_bytes, threads=threads, repeats=args.repeats)
    best = bandwidth[f"threads_{threads}"]["best_GBps"]
    report: dict[str, Any] = {
        "command": " ".join(["m2hri", *sys.argv[1:]]), "machine": info, "bandwidth": bandwidth,
        "bandwidth_used_GBps": best, "models": {},
    }
    if args.cache_curve:
        report["cache_curve_GBps"] = cache_curve(
            [16 << 20, 64 << 20, 256 << 20, GiB, buffer_bytes], threads=threads
        )
    for name in names:
        path = resolve(name)
        gguf = read_gguf(path)
        print(f"{path.name}: decode, {threads} threads", file=sys.stderr)
        main = decode_speed(
            path,
            n_threads=threads,
            prompt_tokens=args.prompt_tokens,
            gen_tokens=args.gen_tokens,
            n_batch=cfg.llm.n_batch,
        )
        context = args.prompt_tokens + args.gen_tokens // 2  # mean cached positions while generating
        entry = {"file": path.name, "bytes_by_type": gguf.bytes_by_type(), "decode": main,
                 **model_figures(gguf, best, main, context)}
        if args.variants:
            entry["variants"] = _variants(path, threads, args, cfg.llm.n_batch)
        report["models"][name] = entry
    return report


def _variants(path: Path, threads: int, args: argparse.Namespace, n_batch: int) -> list[dict[str, Any]]:
    """The settings that could move decode speed, each changed alone from the main run."""
    # n_batch is left out: it only splits the prompt, and decode evaluates one token per call
    changes: list[dict[str, Any]] = [{"n_threads": 1}, {"flash_attn": True}, {"use_mlock": True},
                                     {"use_mmap": False}]
    out = []
    for change in changes:
        kwargs: dict[str, Any] = {"n_threads": threads, "n_batch": n_batch, **change}
        print(f"{path.name}: variant {change}", file=sys.stderr)
        try:
            out.append(
                decode_speed(path, prompt_tokens=args.prompt_tokens, gen_tokens=args.gen_tokens, **kwargs)
            )
        except (ValueError, RuntimeError, OSError) as exc:  # mlock beyond RLIMIT_MEMLOCK, for one
            out.append({**change, "error": str(exc)})
    return out


def markdown(report: dict[str, Any]) -> str:
    """The table docs/BENCHMARKS.md shows."""
    rows = ["| model | weights read / token | roofline tok/s | measured tok/s | ratio | effective GB/s |",
            "|---|---|---|---|---|---|"]
    for name, m in report["models"].items():
        rows.append(f"| {name} | {m['bytes_per_token'] / 1e6:.0f} MB | {m['roofline_tok_s']:.1f} | "
                    f"{m['gen_tok_s']:.1f} | {m['ratio']:.2f} | {m['effective_GBps']:.1f} |")
    return "\n".join(rows)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``bench roofline`` to the ``bench`` subcommands."""
    p = sub.add_parser("roofline", help="decode tokens/s against this machine's memory-bandwidth limit")
    p.add_argument("--config", default="configs/twin-ci.toml")
    p.add_argument("--model", action="append", default=None,
                   help="a manifest name or GGUF path; repeat for several (default: the config's llm.model)")
    p.add_argument(
        "--threads", type=int, default=None, help="llama.cpp and bandwidth threads (default llm.n_threads)"
    )
    p.add_argument(
        "--buffer-mb", type=int, default=None, help="bandwidth buffer (default max(4 GiB, 8 x LLC))"
    )
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--prompt-tokens", type=int, default=256)
    p.add_argument("--gen-tokens", type=int, default=64)
    p.add_argument("--variants", action="store_true", help="also decode with each setting changed alone")
    p.add_argument("--cache-curve", action="store_true", help="also read bandwidth by buffer size")
    p.add_argument("--json", type=Path, default=None)
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    from m2hri_edge.cli import print_json

    report = run_roofline(args)
    print_json(report, args.json)
    print(markdown(report), file=sys.stderr)
    return 0
