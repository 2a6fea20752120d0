"""Trains the addressee model: all-MiniLM-L6-v2 fine-tuned to match a reply with its addressee's lines.

Design: a bi-encoder, each line embedded on its own, so at run time every line is embedded once
and cached and a turn costs one short forward pass (the reply). A candidate is the mean of its last lines'
embeddings; the score is the cosine of the reply to it. Loss: cross-entropy over the item's candidates (the
other speakers of the window are the hard negatives), and with ``in_batch`` also over the other examples'
candidates that share no line with the addressee's (more negatives at no extra encoding). The embeddings
and the lower layers stay frozen, so only the top layers are shipped (an overlay over the PyPI-carried
base, fp16). The forward pass is written here in torch to mirror :mod:`m2hri_edge.backends.minilm_numpy`
operation by operation: the shipped layers run in that numpy encoder, never through transformers.

Imports torch: load this module only in the training command.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from m2hri_edge.coordination.addressee_data import Example

SCALE = 20.0  # logit scale of the cosine scores (sentence-transformers' default for contrastive losses)
MAX_TOKENS = 64  # per line, at training and at run time
ADAPTER_FILE = "addressee-minilm.safetensors"


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 1
    batch: int = 16
    lr: float = 2e-5
    seed: int = 0
    limit: int | None = None  # training examples used (a seeded sample of blocks)
    val_limit: int = 2000
    trainable_layers: int = 3  # the top layers fine-tuned and shipped
    block: int = 4  # contiguous examples kept together: neighbours share context lines, embedded once
    checkpoint_every_s: float = 120.0
    warmup_steps: int = 30
    in_batch: bool = False  # the other examples' candidates are negatives too (those sharing no line)


class _Layer(torch.nn.Module):
    q: torch.nn.Linear
    k: torch.nn.Linear
    v: torch.nn.Linear
    o: torch.nn.Linear
    i: torch.nn.Linear
    f: torch.nn.Linear
    n1: torch.nn.LayerNorm
    n2: torch.nn.LayerNorm

    def __init__(self, get: Callable[[str], torch.Tensor], prefix: str, eps: float) -> None:
        super().__init__()
        self.eps = eps
        names = {"q": "attention.self.query", "k": "attention.self.key", "v": "attention.self.value",
                 "o": "attention.output.dense", "i": "intermediate.dense", "f": "output.dense"}
        self.keys = {}
        for short, name in names.items():
            w, b = get(f"{prefix}.{name}.weight"), get(f"{prefix}.{name}.bias")
            lin = torch.nn.Linear(w.shape[1], w.shape[0])
            lin.weight.data.copy_(w)
            lin.bias.data.copy_(b)
            setattr(self, short, lin)
            self.keys[short] = f"{prefix}.{name}"
        for short, name in (("n1", "attention.output.LayerNorm"), ("n2", "output.LayerNorm")):
            ln = torch.nn.LayerNorm(get(f"{prefix}.{name}.weight").shape[0], eps=eps)
            ln.weight.data.copy_(get(f"{prefix}.{name}.weight"))
            ln.bias.data.copy_(get(f"{prefix}.{name}.bias"))
            setattr(self, short, ln)
            self.keys[short] = f"{prefix}.{name}"

    def forward(self, x: torch.Tensor, keep: torch.Tensor, heads: int) -> torch.Tensor:
        rows, length, hidden = x.shape
        q, k, v = (getattr(self, n)(x).view(rows, length, heads, -1).transpose(1, 2) for n in "qkv")
        ctx = F.scaled_dot_product_attention(q, k, v, attn_mask=keep[:, None, None, :])
        x = self.n1(x + self.o(ctx.transpose(1, 2).reshape(rows, length, hidden)))
        return self.n2(x + self.f(F.gelu(self.i(x))))

    def exported(self) -> dict[str, torch.Tensor]:
        out = {}
        for short, key in self.keys.items():
            mod = getattr(self, short)
            out[f"{key}.weight"] = mod.weight.detach()
            out[f"{key}.bias"] = mod.bias.detach()
        return out


class Encoder(torch.nn.Module):
    """BERT forward pass, mean pooling and L2 normalization; the lower layers run without gradients."""

    def __init__(self, base: Path, trainable_layers: int) -> None:
        super().__init__()
        from safetensors.torch import load_file
        from tokenizers import Tokenizer

        config = json.loads((base / "config.json").read_text(encoding="utf-8"))
        tensors = load_file(str(base / "model.safetensors"))

        def get(name: str) -> torch.Tensor:
            return tensors[name] if name in tensors else tensors[f"bert.{name}"]

        self.heads = int(config["num_attention_heads"])
        eps = float(config["layer_norm_eps"])
        self.word = get("embeddings.word_embeddings.weight")
        self.position = get("embeddings.position_embeddings.weight")
        self.token_type = get("embeddings.token_type_embeddings.weight")
        self.emb_norm = torch.nn.LayerNorm(self.word.shape[1], eps=eps)
        self.emb_norm.weight.data.copy_(get("embeddings.LayerNorm.weight"))
        self.emb_norm.bias.data.copy_(get("embeddings.LayerNorm.bias"))
        n = int(config["num_hidden_layers"])
        self.layers = torch.nn.ModuleList(_Layer(get, f"encoder.layer.{i}", eps) for i in range(n))
        self.frozen = n - max(1, min(n, trainable_layers))
        for p in [
            *self.emb_norm.parameters(),
            *(p for layer in self.layers[: self.frozen] for p in layer.parameters()),
        ]:
            p.requires_grad_(False)
        self.tokenizer = Tokenizer.from_file(str(base / "tokenizer.json"))
        self.tokenizer.no_padding()
        self.tokenizer.enable_truncation(max_length=MAX_TOKENS)

    def trainable(self) -> list[torch.nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def exported(self) -> dict[str, torch.Tensor]:
        """The fine-tuned layers under the base model's tensor names."""
        out: dict[str, torch.Tensor] = {}
        for layer in self.layers[self.frozen:]:
            out.update(layer.exported())  # type: ignore[operator]  # ModuleList items are typed as Module
        return out

    def embed(self, texts: Sequence[str], max_batch_tokens: int = 4096) -> torch.Tensor:
        """(len(texts), hidden) unit vectors; rows sorted by length into chunks to keep padding small."""
        enc = self.tokenizer.encode_batch(list(texts))
        lengths = np.array([len(e.ids) for e in enc])
        order = np.argsort(-lengths, kind="stable")
        out: list[torch.Tensor | None] = [None] * len(texts)
        start = 0
        while start < len(order):
            rows = order[start:start + max(1, max_batch_tokens // int(lengths[order[start]]))]
            width = int(lengths[rows[0]])
            ids = torch.zeros((len(rows), width), dtype=torch.long)
            for i, r in enumerate(rows):
                ids[i, : lengths[r]] = torch.tensor(enc[r].ids)
            keep = torch.arange(width)[None, :] < torch.tensor(lengths[rows])[:, None]
            vecs = self._encode(ids, keep)
            for i, r in enumerate(rows):
                out[r] = vecs[i]
            start += len(rows)
        return torch.stack(out)  # type: ignore[arg-type]

    def _encode(self, ids: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            x = self.word[ids] + self.position[: ids.shape[1]] + self.token_type[0]
            x = self.emb_norm(x)
            for layer in self.layers[: self.frozen]:
                x = layer(x, keep, self.heads)
        for layer in self.layers[self.frozen:]:
            x = layer(x, keep, self.heads)
        w = keep.to(x.dtype)[:, :, None]
        pooled = (x * w).sum(1) / w.sum(1).clamp_min(1e-9)
        return F.normalize(pooled, dim=-1)


def example_logits(vec: dict[str, torch.Tensor], ex: Example) -> torch.Tensor:
    """SCALE x cosine of the reply to each candidate's mean
    line embedding (-inf for a candidate with none)."""
    r = vec[ex.reply]
    scores = []
    for lines in ex.lines:
        if not lines:
            scores.append(torch.tensor(-1e4))
            continue
        c = F.normalize(torch.stack([vec[t] for t in lines]).mean(0), dim=0)
        scores.append(SCALE * (r @ c))
    return torch.stack(scores)


def _texts(batch: Sequence[Example]) -> list[str]:
    return list(
        dict.fromkeys(t for ex in batch for t in (ex.reply, *(x for lines in ex.lines for x in lines)))
    )


def batches(examples: Sequence[Example], cfg: TrainConfig, epoch: int) -> list[list[int]]:
    """Example indices per step: seeded shuffle of contiguous blocks, ``batch`` examples a step."""
    blocks = [list(range(i, min(i + cfg.block, len(examples)))) for i in range(0, len(examples), cfg.block)]
    rng = np.random.default_rng(cfg.seed * 1000 + epoch)
    flat = [i for b in (blocks[j] for j in rng.permutation(len(blocks))) for i in b]
    return [flat[i:i + cfg.batch] for i in range(0, len(flat), cfg.batch)]


def sample(examples: Sequence[Example], limit: int | None, seed: int, block: int) -> list[Example]:
    """A seeded sample of about ``limit`` examples, whole blocks, in their original order."""
    if limit is None or limit >= len(examples):
        return list(examples)
    n_blocks = math.ceil(len(examples) / block)
    keep = np.sort(np.random.default_rng(seed).permutation(n_blocks)[: max(1, limit // block)])
    return [examples[i] for b in keep for i in range(b * block, min((b + 1) * block, len(examples)))]


@torch.no_grad()
def evaluate(encoder: Encoder, examples: Sequence[Example]) -> dict[str, float]:
    """Accuracy of the top-scored candidate, per kind (and IRC implicit / explicit-with-names-removed)."""
    encoder.eval()
    texts = _texts(examples)
    vecs = encoder.embed(texts)
    vec = dict(zip(texts, vecs, strict=True))
    hits: dict[str, list[bool]] = {}
    for ex in examples:
        right = int(torch.argmax(example_logits(vec, ex))) == ex.target
        key = ex.kind if ex.kind != "irc" else f"irc_{'explicit' if ex.explicit else 'implicit'}"
        hits.setdefault(key, []).append(right)
    encoder.train()
    return {k: round(float(np.mean(v)), 4) for k, v in sorted(hits.items())} | {
        f"n_{k}": len(v) for k, v in sorted(hits.items())}


def _lr(cfg: TrainConfig, step: int, total: int) -> float:
    """Linear warm-up, then linear decay to zero: a function of the step, so a resumed run continues it."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    return cfg.lr * max(0.0, (total - step) / max(1, total - cfg.warmup_steps))


def _save_checkpoint(path: Path, encoder: Encoder, opt: torch.optim.Optimizer, state: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save({"params": {k: v for k, v in encoder.state_dict().items() if not k.startswith("layers.")
                           or int(k.split(".")[1]) >= encoder.frozen},
                "optimizer": opt.state_dict(), "state": state}, tmp)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _progress(done: int, total: int, loss: float, started: float, first: int) -> None:
    rate = (time.perf_counter() - started) / max(1, done - first)
    width = 30
    bar = "#" * int(width * done / max(1, total))
    eta = rate * (total - done) / 60
    print(f"[{bar:<{width}}] {done}/{total} loss {loss:.3f} {rate:.2f} s/step eta {eta:.1f} min",
          file=sys.stderr, flush=True)


def train(train_set: Sequence[Example], val_set: Sequence[Example], base: Path, out: Path, cfg: TrainConfig,
          *, log_every: int = 10, stop_after: int | None = None, end_at: int | None = None) -> dict[str, Any]:
    """Fine-tunes, checkpointing to ``out/checkpoint.pt`` (a rerun with the same arguments resumes), and
    writes the shipped layers to ``out/ADAPTER_FILE`` and the figures to ``out/training.json``.

    ``stop_after`` ends the run after that many steps with a checkpoint, as an interruption would.
    ``end_at`` ends training at that step of the planned schedule and exports (a shorter run whose
    weights are the same as the full run's at that step; a rerun with a larger ``end_at`` resumes).
    """
    torch.manual_seed(cfg.seed)
    out.mkdir(parents=True, exist_ok=True)
    encoder = Encoder(base, cfg.trainable_layers)
    opt = torch.optim.AdamW(encoder.trainable(), lr=cfg.lr, weight_decay=0.01)
    ckpt = out / "checkpoint.pt"
    plan = [batches(train_set, cfg, e) for e in range(cfg.epochs)]
    total = sum(len(p) for p in plan)
    state = _resumed(ckpt, encoder, opt, cfg, total, val_set)
    started, first, last_save = time.perf_counter(), state["step"], time.perf_counter()
    encoder.train()
    step = 0
    for epoch, steps in enumerate(plan):
        for idx in steps:
            step += 1
            if step <= state["step"]:
                continue
            if end_at is not None and step > end_at:
                break
            batch = [train_set[i] for i in idx]
            loss = _step(encoder, opt, batch, _lr(cfg, step - 1, total), cfg.in_batch)
            state["step"] = step
            state["losses"].append(round(loss, 4))
            if step % log_every == 0 or step == total:
                _progress(step, total, float(np.mean(state["losses"][-log_every:])), started, first)
            if stop_after is not None and step >= stop_after:
                state["seconds"] += time.perf_counter() - last_save
                _save_checkpoint(ckpt, encoder, opt, state)
                return {"stopped_at": step}
            if time.perf_counter() - last_save >= cfg.checkpoint_every_s:
                state["seconds"] += time.perf_counter() - last_save
                last_save = time.perf_counter()
                _save_checkpoint(ckpt, encoder, opt, state)
        if end_at is not None and step > end_at:
            break
        if step > first and not any(v.get("epoch") == epoch + 1 for v in state["validation"]):
            state["validation"].append({"step": step, "epoch": epoch + 1, **evaluate(encoder, val_set)})
            print(f"validation after epoch {epoch + 1}: {state['validation'][-1]}", file=sys.stderr)
            state["seconds"] += time.perf_counter() - last_save
            last_save = time.perf_counter()
            _save_checkpoint(ckpt, encoder, opt, state)
    if state["validation"][-1]["step"] != state["step"]:
        state["validation"].append({"step": state["step"], **evaluate(encoder, val_set)})
        print(f"validation at step {state['step']}: {state['validation'][-1]}", file=sys.stderr)
    state["seconds"] += time.perf_counter() - last_save
    _save_checkpoint(ckpt, encoder, opt, state)
    return _export(encoder, out, cfg, state, base)


def _resumed(ckpt: Path, encoder: Encoder, opt: torch.optim.Optimizer, cfg: TrainConfig, total: int,
             val_set: Sequence[Example]) -> dict[str, Any]:
    """The run's state: from ``ckpt`` (its parameters and optimizer loaded) when one was written with the
    same settings, else a new one with the validation before training."""
    state: dict[str, Any] = {"step": 0, "config": asdict(cfg), "validation": [], "seconds": 0.0, "losses": [],
                             "planned": total}
    if ckpt.is_file():
        saved = torch.load(ckpt, weights_only=False)
        if saved["state"]["config"] != asdict(cfg):
            raise ValueError(f"{ckpt} was written with other settings {saved['state']['config']}; "
                             f"use another --out or the same settings")
        encoder.load_state_dict(saved["params"], strict=False)
        opt.load_state_dict(saved["optimizer"])
        state = saved["state"]
        print(f"resuming at step {state['step']}/{total}", file=sys.stderr)
    else:
        state["validation"].append({"step": 0, **evaluate(encoder, val_set)})
        print(f"validation before training: {state['validation'][-1]}", file=sys.stderr)
    return state


def batch_loss(vec: dict[str, torch.Tensor], batch: Sequence[Example], in_batch: bool) -> torch.Tensor:
    """Mean cross-entropy of each reply over its own candidates and, with ``in_batch``, the other examples'
    candidates that share no line with its addressee's (one sharing a line may be its addressee)."""
    owner, lines, means = [], [], []
    for i, ex in enumerate(batch):
        for j, cand in enumerate(ex.lines):
            if cand:
                owner.append((i, j))
                lines.append(frozenset(cand))
                means.append(F.normalize(torch.stack([vec[t] for t in cand]).mean(0), dim=0))
    table = torch.stack(means)
    losses = []
    for i, ex in enumerate(batch):
        target = owner.index((i, ex.target))
        cols = [k for k, (o, _) in enumerate(owner)
                if o == i or (in_batch and not lines[k] & lines[target])]
        logits = SCALE * (table[cols] @ vec[ex.reply])
        losses.append(F.cross_entropy(logits[None], torch.tensor([cols.index(target)])))
    return torch.stack(losses).mean()


def _step(
    encoder: Encoder, opt: torch.optim.Optimizer, batch: Sequence[Example], lr: float, in_batch: bool
) -> float:
    """One optimizer step on ``batch`` at learning rate ``lr``; its mean loss."""
    texts = _texts(batch)
    vec = dict(zip(texts, encoder.embed(texts), strict=True))
    loss = batch_loss(vec, batch, in_batch)
    for group in opt.param_groups:
        group["lr"] = lr
    opt.zero_grad()
    loss.backward()  # type: ignore[no-untyped-call]  # untyped in torch's stubs
    torch.nn.utils.clip_grad_norm_(encoder.trainable(), 1.0)
    opt.step()
    return float(loss.item())


def _export(
    encoder: Encoder, out: Path, cfg: TrainConfig, state: dict[str, Any], base: Path
) -> dict[str, Any]:
    from safetensors.torch import save_file

    meta = {"base": base.name, "layers": ",".join(str(i) for i in range(encoder.frozen, len(encoder.layers))),
            "max_tokens": str(MAX_TOKENS), "scale": str(SCALE), "config": json.dumps(asdict(cfg)),
            "validation": json.dumps(state["validation"][-1] if state["validation"] else {})}
    tensors = {k: v.to(torch.float16).contiguous() for k, v in encoder.exported().items()}
    save_file(tensors, str(out / ADAPTER_FILE), metadata=meta)
    report = {
        "config": asdict(cfg),
        "steps": state["step"],
        "planned_steps": state.get("planned", state["step"]),
        "train_seconds": round(state["seconds"], 1),
        "validation": state["validation"],
        "adapter": str(out / ADAPTER_FILE),
    }
    (out / "training.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return report
