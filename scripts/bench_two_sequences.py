"""What persona guidance would cost if the reply and its guide were decoded in one llama.cpp batch.

Guidance (docs/ARCHITECTURE.md, Planning) now decodes every reply token twice: once in the planner's
context, once in the guide's own context under the mirror prompt, each a separate decode that reads
all the weights. One context holding both as two sequences could decode both tokens in one call.
This times, per generated token after a prompt of ``--prompt-tokens`` in each sequence:

- one sequence alone (an unguided reply);
- two sequences, one decode each (what guidance does now, in one context here);
- two sequences in one decode of two tokens (the batched alternative).

    .venv/bin/python scripts/bench_two_sequences.py --model qwen2.5-coder-1.5b-instruct-q4_k_m
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


class TwoSequences:
    """A raw llama.cpp context with room for two sequences and a batch to fill by hand."""

    def __init__(self, model_path: Path, *, n_ctx: int, n_threads: int) -> None:
        import llama_cpp as lib

        self.lib = lib
        lib.llama_backend_init()
        self.model = lib.llama_model_load_from_file(str(model_path).encode(), lib.llama_model_default_params())
        if not self.model:
            raise RuntimeError(f"llama.cpp could not load {model_path}")
        params = lib.llama_context_default_params()
        params.n_ctx, params.n_batch, params.n_ubatch = n_ctx, 512, 512
        params.n_seq_max, params.kv_unified = 2, True
        params.n_threads = params.n_threads_batch = n_threads
        self.ctx = lib.llama_init_from_model(self.model, params)
        self.batch = lib.llama_batch_init(512, 0, 2)
        self.vocab = lib.llama_model_get_vocab(self.model)

    def tokens(self, text: str, limit: int) -> list[int]:
        data = text.encode()
        out = (self.lib.llama_token * (len(data) + 8))()  # never more tokens than bytes (+ BOS)
        n = self.lib.llama_tokenize(self.vocab, data, len(data), out, len(data) + 8, True, False)
        if n < limit:
            raise ValueError(f"the prompt text has {n} tokens, fewer than the {limit} asked for")
        return list(out[:limit])

    def decode(self, items: Sequence[tuple[int, int, int]]) -> None:
        """One llama_decode of (token, position, sequence) items, logits for each."""
        b = self.batch
        b.n_tokens = len(items)
        for i, (token, pos, seq) in enumerate(items):
            b.token[i], b.pos[i], b.n_seq_id[i], b.logits[i] = token, pos, 1, True
            b.seq_id[i][0] = seq
        if self.lib.llama_decode(self.ctx, b) != 0:
            raise RuntimeError("llama_decode failed")

    def forget_after(self, pos: int) -> None:
        memory = self.lib.llama_get_memory(self.ctx)
        for seq in (0, 1):
            self.lib.llama_memory_seq_rm(memory, seq, pos, -1)

    def close(self) -> None:
        self.lib.llama_batch_free(self.batch)
        self.lib.llama_free(self.ctx)
        self.lib.llama_model_free(self.model)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="qwen2.5-coder-1.5b-instruct-q4_k_m", help="a manifest name or a .gguf path")
    ap.add_argument("--prompt-tokens", type=int, default=400)
    ap.add_argument("--steps", type=int, default=40, help="generated tokens timed per way (default: %(default)s)")
    ap.add_argument("--rounds", type=int, default=3, help="the three ways alternate this many times")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    for flag, value in (("--prompt-tokens", args.prompt_tokens), ("--steps", args.steps), ("--rounds", args.rounds)):
        if value < 1:
            ap.error(f"{flag}: expected a positive number, got {value}")

    from m2hri_edge.model_manager import resolve

    ctx = TwoSequences(resolve(args.model), n_ctx=2 * (args.prompt_tokens + args.steps) + 64, n_threads=args.threads)
    try:
        words = " ".join(f"line {i}: the robot answers the user about hobbies and studying." for i in range(400))
        prompt = ctx.tokens(words, args.prompt_tokens)
        n = len(prompt)
        for seq in (0, 1):
            for start in range(0, n, 512):
                ctx.decode([(t, start + i, seq) for i, t in enumerate(prompt[start:start + 512])])
        ways = {
            "one sequence": lambda k: ctx.decode([(prompt[k % n], n + k, 0)]),
            "two sequences, two decodes": lambda k: (ctx.decode([(prompt[k % n], n + k, 0)]),
                                                    ctx.decode([(prompt[k % n], n + k, 1)])),
            "two sequences, one decode": lambda k: ctx.decode([(prompt[k % n], n + k, 0), (prompt[k % n], n + k, 1)]),
        }
        times: dict[str, list[float]] = {name: [] for name in ways}
        for _ in range(args.rounds):
            for name, step in ways.items():
                ctx.forget_after(n)
                for k in range(args.steps):
                    start = time.perf_counter()
                    step(k)
                    times[name].append(time.perf_counter() - start)
        ctx.forget_after(n)
    finally:
        ctx.close()
    base = float(np.median(times["one sequence"]))
    print(f"{Path(str(args.model)).name}, prompt {n} tokens per sequence, {args.rounds} x {args.steps} tokens per way")
    print("| per generated token | p50 ms | p90 ms | p50 vs one sequence |")
    print("|---|---|---|---|")
    for name, values in times.items():
        ms = np.asarray(values) * 1000
        print(f"| {name} | {np.percentile(ms, 50):.1f} | {np.percentile(ms, 90):.1f} | {np.median(values) / base:.2f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
