"""``m2hri train addressee`` on a tiny random BERT and a toy dataset built here (seconds, no shared data)."""

from __future__ import annotations

import gzip
import json
import random
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
F = torch.nn.functional
pytest.importorskip("tokenizers")
pytest.importorskip("safetensors")

from m2hri_edge.cli import main  # noqa: E402
from m2hri_edge.coordination import addressee_train as T  # noqa: E402
from m2hri_edge.coordination.addressee_data import load_training_examples, split  # noqa: E402
from m2hri_edge.coordination.addressee_model import AddresseeModel  # noqa: E402

# the reply says the second word of a pair, the addressee's line the first: a random model knows nothing of it
PAIRS = [
    ("ping", "pong"),
    ("foo", "bar"),
    ("red", "blue"),
    ("cat", "dog"),
    ("sun", "moon"),
    ("salt", "pepper"),
]
FILLER = ["the", "a", "is", "it", "so", "now", "here", "then"]


def _tiny_base(folder: Path) -> Path:
    from safetensors.numpy import save_file
    from tokenizers import Tokenizer
    from tokenizers.models import WordLevel
    from tokenizers.pre_tokenizers import Whitespace
    from tokenizers.processors import TemplateProcessing

    words = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", *FILLER, *(w for p in PAIRS for w in p), "alice", "bob"]
    vocab = {w: i for i, w in enumerate(words)}
    tok = Tokenizer(WordLevel(vocab, unk_token="[UNK]"))
    tok.pre_tokenizer = Whitespace()
    tok.post_processor = TemplateProcessing(
        single="[CLS] $A [SEP]", special_tokens=[("[CLS]", 2), ("[SEP]", 3)]
    )
    folder.mkdir(parents=True)
    tok.save(str(folder / "tokenizer.json"))
    h, inner, layers = 32, 64, 2
    config = {"model_type": "bert", "hidden_size": h, "num_attention_heads": 2, "num_hidden_layers": layers,
              "intermediate_size": inner, "max_position_embeddings": 64, "layer_norm_eps": 1e-12,
              "hidden_act": "gelu", "vocab_size": len(words), "type_vocab_size": 2}
    (folder / "config.json").write_text(json.dumps(config))
    (folder / "sentence_bert_config.json").write_text(
        json.dumps({"max_seq_length": 64, "do_lower_case": False})
    )
    (folder / "modules.json").write_text(json.dumps([
        {"idx": 0, "name": "0", "path": "", "type": "sentence_transformers.models.Transformer"},
        {"idx": 1, "name": "1", "path": "1_Pooling", "type": "sentence_transformers.models.Pooling"}]))
    (folder / "1_Pooling").mkdir()
    (folder / "1_Pooling" / "config.json").write_text(json.dumps(
        {"word_embedding_dimension": h, "pooling_mode_mean_tokens": True}))
    rng = np.random.default_rng(0)

    def w(*shape: int) -> np.ndarray:
        return (rng.standard_normal(shape) * 0.2).astype(np.float32)

    t = {
        "embeddings.word_embeddings.weight": w(len(words), h),
        "embeddings.position_embeddings.weight": w(64, h),
        "embeddings.token_type_embeddings.weight": w(2, h),
        "embeddings.LayerNorm.weight": np.ones(h, np.float32),
        "embeddings.LayerNorm.bias": np.zeros(h, np.float32),
    }
    for i in range(layers):
        p = f"encoder.layer.{i}"
        for name, (o, n) in {"attention.self.query": (h, h), "attention.self.key": (h, h),
                             "attention.self.value": (h, h), "attention.output.dense": (h, h),
                             "intermediate.dense": (inner, h), "output.dense": (h, inner)}.items():
            t[f"{p}.{name}.weight"], t[f"{p}.{name}.bias"] = w(o, n), np.zeros(o, np.float32)
        for name in ("attention.output.LayerNorm", "output.LayerNorm"):
            t[f"{p}.{name}.weight"], t[f"{p}.{name}.bias"] = np.ones(h, np.float32), np.zeros(h, np.float32)
    save_file(t, str(folder / "model.safetensors"))
    return folder


def _item(rng: random.Random, day: int, n: int) -> dict:
    (a1, a2), (b1, _) = rng.sample(PAIRS, 2)
    target, other = rng.sample(["alice", "bob"], 2)
    filler = lambda: " ".join(rng.sample(FILLER, 2))  # noqa: E731
    context = [
        {"speaker": target, "text": f"{filler()} {a1}"},
        {"speaker": other, "text": f"{b1} {filler()}"},
    ]
    rng.shuffle(context)
    return {
        "id": f"day{day}:{n}",
        "context": context,
        "speaker": "carol",
        "text": f"{filler()} {a2} {target}",
        "candidates": ["alice", "bob"],
        "addressee": target,
        "explicit": True,
    }


def _toy_data(folder: Path, n: int = 160) -> Path:
    rng = random.Random(1)
    folder.mkdir(parents=True)
    rows = [_item(rng, i % 12, i) for i in range(n)]
    for name, part in (
        ("addressee_irc_train.jsonl.gz", rows[: n // 2]),
        ("addressee_2way_train.jsonl.gz", rows[n // 2 :]),
    ):
        with gzip.open(folder / name, "wt", encoding="utf-8") as fh:
            fh.writelines(json.dumps(r) + "\n" for r in part)
    return folder


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("addressee")
    return _tiny_base(root / "base"), _toy_data(root / "data")


CFG = T.TrainConfig(epochs=8, batch=8, lr=3e-3, seed=3, trainable_layers=1, block=2, warmup_steps=2)


def _run(toy: tuple[Path, Path], out: Path, **kw: object) -> dict:
    torch.set_num_threads(1)
    train_set, val_set = split(load_training_examples(toy[1]), share=0.25)
    return T.train(train_set, val_set, toy[0], out, CFG, log_every=1000, **kw)


def test_learns_a_separable_toy_signal_and_names_are_stripped(toy: tuple[Path, Path], tmp_path: Path) -> None:
    examples = load_training_examples(toy[1])
    assert all("alice" not in e.reply and "bob" not in e.reply for e in examples)
    report = _run(toy, tmp_path / "run")
    before, after = report["validation"][0], report["validation"][-1]
    assert after["irc_explicit"] >= 0.9 and after["two_way"] >= 0.9, report["validation"]
    assert before["irc_explicit"] + before["two_way"] < after["irc_explicit"] + after["two_way"] - 0.4


def test_an_interrupted_run_resumes_to_the_same_weights(toy: tuple[Path, Path], tmp_path: Path) -> None:
    from safetensors.numpy import load_file

    _run(toy, tmp_path / "whole")
    assert _run(toy, tmp_path / "cut", stop_after=7) == {"stopped_at": 7}
    assert (tmp_path / "cut" / "checkpoint.pt").is_file() and not (tmp_path / "cut" / T.ADAPTER_FILE).exists()
    # a run ended early (--steps) exports at that step, and a rerun without it goes on from there
    assert _run(toy, tmp_path / "cut", end_at=12)["steps"] == 12
    assert (tmp_path / "cut" / T.ADAPTER_FILE).is_file()
    report = _run(toy, tmp_path / "cut")
    assert report["steps"] == sum(len(T.batches(split(load_training_examples(toy[1]), 0.25)[0], CFG, e))
                                  for e in range(CFG.epochs))
    whole, cut = (
        load_file(str(tmp_path / "whole" / T.ADAPTER_FILE)),
        load_file(str(tmp_path / "cut" / T.ADAPTER_FILE)),
    )
    assert whole.keys() == cut.keys() and all(np.array_equal(whole[k], cut[k]) for k in whole)
    # only the fine-tuned top layer is shipped
    assert {k.split(".")[2] for k in whole} == {"1"}


def test_the_numpy_runtime_scores_as_the_training_encoder(toy: tuple[Path, Path], tmp_path: Path) -> None:
    _run(toy, tmp_path / "run")
    from safetensors.torch import load_file

    encoder = T.Encoder(toy[0], CFG.trainable_layers)
    encoder.load_state_dict({f"layers.1.{_short(k)}": v.float() for k, v in
                             load_file(str(tmp_path / "run" / T.ADAPTER_FILE)).items()}, strict=False)
    ex = load_training_examples(toy[1])[0]
    with torch.no_grad():
        texts = T._texts([ex])
        want = T.example_logits(dict(zip(texts, encoder.embed(texts), strict=True)), ex).numpy() / T.SCALE
    model = AddresseeModel(toy[0], tmp_path / "run" / T.ADAPTER_FILE)
    got = model.scores(ex.reply, dict(zip(["a", "b"], ex.lines, strict=True)))
    assert np.allclose([got["a"], got["b"]], want, atol=1e-4)


def test_laid_over_the_coordinators_embedder_the_model_scores_the_same(toy: tuple[Path, Path],
                                                                        tmp_path: Path) -> None:
    from m2hri_edge.backends.minilm_numpy import NumpyMiniLMEmbedder

    _run(toy, tmp_path / "run")
    ex = load_training_examples(toy[1])[0]
    lines = dict(zip(["a", "b"], ex.lines, strict=True))
    alone = AddresseeModel(toy[0], tmp_path / "run" / T.ADAPTER_FILE).scores(ex.reply, lines)
    embedder = NumpyMiniLMEmbedder(toy[0])
    over = AddresseeModel(toy[0], tmp_path / "run" / T.ADAPTER_FILE, trunk_of=embedder)
    embedder.embed([ex.reply])  # the coordinator's embedder first: the model reuses its lower layer's pass
    assert over.scores(ex.reply, lines) == pytest.approx(alone, abs=1e-6)
    assert over._vectors().embedder._trunk is embedder._trunk is not None  # only the top layer is its own


def test_in_batch_negatives_add_the_other_items_candidates_that_share_no_line() -> None:
    from m2hri_edge.coordination.addressee_data import Example

    v = {t: F.normalize(torch.tensor(x, dtype=torch.float32), dim=0) for t, x in {
        "r1": [1, 0.9, 0.9], "a": [1, 0.8, 0.9], "b": [0.8, 1, 0.9],
        "r2": [0.9, 0.9, 1], "c": [0.8, 0.9, 1], "shared": [1, 0.9, 0.8]}.items()}
    one = Example("r1", (("a",), ("b",)), 0, "irc", "d1")
    # the second item's other candidate said what the first's addressee said: never the first's negative
    two = Example("r2", (("c",), ("a", "shared")), 0, "irc", "d1")
    own = [F.cross_entropy(T.example_logits(v, ex)[None], torch.tensor([ex.target])) for ex in (one, two)]
    assert torch.isclose(T.batch_loss(v, [one, two], in_batch=False), (own[0] + own[1]) / 2)

    def mean(*lines: str) -> torch.Tensor:
        return F.normalize(torch.stack([v[t] for t in lines]).mean(0), dim=0)

    def ce(reply: str, cands: list[torch.Tensor], target: int) -> torch.Tensor:
        logits = T.SCALE * torch.stack([v[reply] @ c for c in cands])
        return F.cross_entropy(logits[None], torch.tensor([target]))

    # one meets two's "c" (no shared line) but not ("a", "shared"); two meets both of one's candidates
    want = (ce("r1", [mean("a"), mean("b"), mean("c")], 0)
            + ce("r2", [mean("a"), mean("b"), mean("c"), mean("a", "shared")], 2)) / 2
    got = T.batch_loss(v, [one, two], in_batch=True)
    assert torch.isclose(got, want) and got > T.batch_loss(v, [one, two], in_batch=False)


_SHORT = {"attention.self.query": "q", "attention.self.key": "k", "attention.self.value": "v",
          "attention.output.dense": "o", "intermediate.dense": "i", "output.dense": "f",
          "attention.output.LayerNorm": "n1", "output.LayerNorm": "n2"}


def _short(key: str) -> str:
    middle, param = key.split(".", 3)[3].rsplit(".", 1)
    return f"{_SHORT[middle]}.{param}"


@pytest.mark.parametrize("make, message", [
    (lambda d: None, "is not a folder"),
    (lambda d: d.mkdir(), "addressee_irc_train.jsonl.gz: no such file"),
    (lambda d: (d.mkdir(), (d / "addressee_irc_train.jsonl.gz").write_text("plain text")), "unreadable"),
    (lambda d: (d.mkdir(), _gz(d / "addressee_irc_train.jsonl.gz", "{not json\n")),
     "addressee_irc_train.jsonl.gz: line 1: not JSON"),
    (lambda d: (d.mkdir(), _gz(d / "addressee_irc_train.jsonl.gz", '\n{"id": "x", "text": "hi"}\n')),
     "line 2"),
])
def test_bad_data_is_a_clear_error_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], make, message
) -> None:
    make(tmp_path / "data")
    code = main(["train", "addressee", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_bad_numbers_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        ["train", "addressee", "--data", str(tmp_path), "--out", str(tmp_path / "o"), "--epochs", "0"]
    )
    assert code == 2 and "--epochs must be at least 1" in capsys.readouterr().err


def _gz(path: Path, text: str) -> None:
    with gzip.open(path, "wt", encoding="utf-8") as fh:
        fh.write(text)


def test_the_command_can_add_the_named_two_way_items_and_strip_context_names(
    toy: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The replies that named their addressee join as two-candidate items; the run trains on them."""
    data = tmp_path / "data"
    data.mkdir()
    rows = []
    for day in range(24):
        context = [{"speaker": "alice", "text": "carol: grub fails"},
                   {"speaker": "bob", "text": "wifi is down"}]
        for i, (addressee, word) in enumerate((("alice", "grub"), ("bob", "wifi"))):
            rows.append({"id": f"d{day}:{10 + i}", "context": context, "speaker": "carol",
                         "text": f"{addressee}: try the {word} fix", "candidates": ["alice", "bob"],
                         "addressee": addressee, "explicit": True})
    _gz(data / "addressee_irc_train.jsonl.gz", "".join(json.dumps(r) + "\n" for r in rows))
    _gz(data / "addressee_2way_train.jsonl.gz", "")
    plain = len(load_training_examples(data))
    named = load_training_examples(data, named_two_way=True, context_vocatives=False)
    assert len(named) > plain and {e.kind for e in named} == {"irc", "named_two_way"}
    assert all(not line.startswith("carol") for e in named for lines in e.lines for line in lines)
    argv = ["train", "addressee", "--data", str(data), "--out", str(tmp_path / "out"), "--base", str(toy[0]),
            "--batch", "8", "--steps", "2", "--named-two-way", "--context-names", "strip"]
    assert main(argv) == 0
    counts = capsys.readouterr().err.split(" examples from ")[0].split()
    assert int(counts[0]) + int(counts[3]) == len(named)  # "N training / M validation"
    assert (tmp_path / "out" / T.ADAPTER_FILE).is_file()
