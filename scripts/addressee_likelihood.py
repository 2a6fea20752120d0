"""Does the chat model's likelihood of a reply tell which of two people it answers? (two-way addressee items)

Issue 7 asks for 80% on the two-way items; the embedding similarity between the reply and each
candidate's lines gets about 74%, and the coordinator's cues add nothing on this set. This measures
the feature BENCHMARKS named as the way past that: the model's log-probability of the reply after
one candidate's line(s), compared between the two candidates (the reply's own prior probability is
the same for both, so the difference is the pointwise mutual information difference).

Prompts, plain text without the chat template (the model continues a chat log):

- ``last``: "<candidate>: <their last line>\\n<speaker>:" then the reply;
- ``last2``: the candidate's last two lines, then the reply;
- ``maxline``: each of the candidate's last four lines on its own, the best of the four;
- ``context``: the last eight lines of the conversation, then "<speaker>: <candidate>:" (IRC's way
  of addressing someone), then the reply.

Each format is reported alone, and combined with the similarity by the conditional logit the
coordinator's address part uses, out of fold over the coordination evaluation's five contiguous
blocks. Nothing here changes the coordinator.

    .venv/bin/python scripts/addressee_likelihood.py --data ../shared/eval/coordination --limit 100 \\
        --model qwen2.5-coder-1.5b-instruct-q4_k_m --formats last maxline
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from m2hri_edge.backends.llama_cpp import eval_after_kept_prefix  # noqa: E402
from m2hri_edge.coordination.evaluation import Case, fit_conditional_logit, load_cases  # noqa: E402
from m2hri_edge.coordination.scoring import SimilarityCache  # noqa: E402

FORMATS = ("last", "last2", "maxline", "context")


class ReplyScorer:
    """Sums the model's log-probabilities of a reply after a prompt, keeping the longest common prefix
    of the previous prompt evaluated (the two candidates' prompts often share their beginning)."""

    def __init__(self, model_path: Path, *, n_ctx: int = 2048, n_threads: int = 2) -> None:
        import llama_cpp

        self._llm = llama_cpp.Llama(model_path=str(model_path), n_ctx=n_ctx, n_threads=n_threads, n_batch=512,
                                    logits_all=True, verbose=False)

    def tokens(self, text: str) -> list[int]:
        return self._llm.tokenize(text.encode("utf-8"), add_bos=False, special=False)

    def log_prob(self, prompt: str, reply: str) -> float:
        """log p(reply | prompt); the reply's tokens are those of " " + reply on their own."""
        llm = self._llm
        if not prompt.strip() or not reply.strip():
            raise ValueError(f"both the prompt and the reply need at least one token (got {prompt!r}, {reply!r})")
        head, tail = self.tokens(prompt), self.tokens(" " + reply)
        if len(head) + len(tail) > llm.n_ctx():
            head = head[-(llm.n_ctx() - len(tail)):]
        eval_after_kept_prefix(llm, head, then=tail)  # the prompt's last token's logits predict the reply's first
        rows = np.asarray(llm.scores[len(head) - 1: len(head) + len(tail) - 1], dtype=np.float64)
        top = rows.max(axis=1, keepdims=True)
        log_z = top[:, 0] + np.log(np.exp(rows - top).sum(axis=1))
        return float(sum(rows[i, t] - log_z[i] for i, t in enumerate(tail)))


def candidate_score(scorer: ReplyScorer, case: Case, candidate: str, fmt: str) -> float:
    said = [text for speaker, text in case.context if speaker == candidate]
    if fmt == "last":
        return scorer.log_prob(f"{candidate}: {said[-1] if said else ''}\n{case.speaker}:", case.text)
    if fmt == "last2":
        lines = "".join(f"{candidate}: {t}\n" for t in said[-2:]) or f"{candidate}:\n"
        return scorer.log_prob(f"{lines}{case.speaker}:", case.text)
    if fmt == "maxline":
        return max(scorer.log_prob(f"{candidate}: {t}\n{case.speaker}:", case.text) for t in (said[-4:] or [""]))
    if fmt == "context":
        log = "".join(f"{s}: {t}\n" for s, t in case.context[-8:])
        return scorer.log_prob(f"{log}{case.speaker}: {candidate}:", case.text)
    raise ValueError(f"unknown format {fmt!r}, should be one of: {', '.join(FORMATS)}")


def max_similarity(similarity: SimilarityCache, case: Case) -> list[float]:
    """Per candidate: the best cosine between the reply and one of their lines (the 74% baseline)."""
    return [similarity.max_similarity(case.text, [text for speaker, text in case.context if speaker == candidate])
            for candidate in case.agents]


def auc(diff: np.ndarray, first_is_right: np.ndarray) -> float:
    """P(the score difference is larger for an item whose first candidate is right), ties half."""
    pos, neg = diff[first_is_right], diff[~first_is_right]
    if not len(pos) or not len(neg):
        return float("nan")
    return float(np.mean((pos[:, None] > neg[None, :]) + 0.5 * (pos[:, None] == neg[None, :])))


def out_of_fold(cases: Sequence[Case], x: np.ndarray, targets: np.ndarray) -> float:
    """Accuracy of the conditional logit over the columns of ``x`` (items x candidates x features),
    each block judged by weights fitted on the others (features scaled on the training blocks)."""
    groups = np.array([c.group for c in cases])
    right = 0
    for block in sorted(set(groups)):
        train, test = groups != block, groups == block
        scale = x[train].reshape(-1, x.shape[2]).std(axis=0) + 1e-9
        w = fit_conditional_logit(list(x[train] / scale), list(targets[train]))
        picks = np.argmax((x[test] / scale) @ w, axis=1)
        right += int(np.sum(picks == targets[test]))
    return right / len(cases)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="the eval/coordination folder")
    ap.add_argument("--limit", type=int, default=100, help="the first N two-way items (default: %(default)s)")
    ap.add_argument("--model", default="qwen2.5-coder-1.5b-instruct-q4_k_m", help="a manifest name or a .gguf path")
    ap.add_argument("--formats", nargs="+", default=["last", "maxline"], choices=FORMATS)
    ap.add_argument("--embed-backend", default="numpy", choices=["numpy", "sentence_transformers", "hash"],
                    help="the similarity's embedder (default: %(default)s; hash only for tests)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None, help="also write every item's scores here")
    args = ap.parse_args(argv)
    if args.limit < 1:
        ap.error(f"--limit: expected a positive number, got {args.limit}")

    from m2hri_edge.backends.factory import make_embedder
    from m2hri_edge.config import EmbedConfig
    from m2hri_edge.model_manager import resolve

    cases = [c for c in load_cases(args.data, limit=args.limit, tasks=["two_way"]) if len(c.agents) == 2]
    targets = np.array([c.agents.index(c.targets[0]) for c in cases])
    embedder = make_embedder(EmbedConfig(backend=args.embed_backend))
    similarity = SimilarityCache(embedder, capacity=4096)  # neighbouring items share most of their context
    sims = np.array([max_similarity(similarity, c) for c in cases])
    scorer = ReplyScorer(resolve(args.model), n_threads=args.threads)
    first_right = targets == 0
    rows = [("similarity alone", float(np.mean(np.argmax(sims, axis=1) == targets)),
             auc(sims[:, 0] - sims[:, 1], first_right), "")]
    scores: dict[str, list[list[float]]] = {}
    for fmt in args.formats:
        start = time.perf_counter()
        lp = []
        for i, case in enumerate(cases, start=1):
            lp.append([candidate_score(scorer, case, a, fmt) for a in case.agents])
            print(f"\r{fmt}: {i}/{len(cases)}", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
        seconds = (time.perf_counter() - start) / len(cases)
        lp_arr = np.array(lp)
        scores[fmt] = lp
        both = np.stack([sims, lp_arr], axis=2)
        rows.append((f"likelihood, {fmt}", float(np.mean(np.argmax(lp_arr, axis=1) == targets)),
                     auc(lp_arr[:, 0] - lp_arr[:, 1], first_right), f"{seconds:.2f} s per item"))
        rows.append((f"similarity + likelihood ({fmt}), out of fold", out_of_fold(cases, both, targets), float("nan"),
                     ""))
    print(f"{len(cases)} two-way items, model {Path(str(args.model)).name}")
    print("| feature | accuracy | AUC | cost |")
    print("|---|---|---|---|")
    for name, acc, area, cost in rows:
        print(f"| {name} | {acc:.3f} | {'' if np.isnan(area) else f'{area:.3f}'} | {cost} |")
    if args.json:
        args.json.write_text(json.dumps({"items": [c.text for c in cases], "targets": targets.tolist(),
                                         "similarity": sims.tolist(), "log_prob": scores}), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
