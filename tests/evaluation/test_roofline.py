"""The roofline's parts: the GGUF reader, bytes per token, the bandwidth probe, and the command."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.evaluation.roofline import GGUFError, GGUFModel, Tensor, read_bandwidth, read_gguf

REPO = Path(__file__).resolve().parents[2]


def _string(text: str) -> bytes:
    raw = text.encode()
    return struct.pack("<Q", len(raw)) + raw


def write_gguf(path: Path, tensors: list[tuple[str, list[int], int]], metadata: dict[str, int]) -> None:
    """A minimal GGUF v3 file: uint32 metadata, one string array (skipped by the reader), tensor infos."""
    kv = b"".join(_string(k) + struct.pack("<II", 4, v) for k, v in metadata.items())
    kv += _string("tokenizer.ggml.tokens") + struct.pack("<IIQ", 9, 8, 2) + _string("a") + _string("bc")
    infos = b"".join(_string(name) + struct.pack("<I", len(dims)) + struct.pack(f"<{len(dims)}Q", *dims)
                     + struct.pack("<IQ", ggml_type, 0) for name, dims, ggml_type in tensors)
    header = b"GGUF" + struct.pack("<IQQ", 3, len(tensors), len(metadata) + 1) + kv + infos
    path.write_bytes(header)


def test_reader_sizes_tensors_by_their_quantization_blocks(tmp_path):
    path = tmp_path / "m.gguf"
    write_gguf(path, [("token_embd.weight", [512, 1000], 12), ("blk.0.attn_q.weight", [512, 512], 14),
                      ("blk.0.attn_norm.weight", [512], 0), ("output.weight", [512, 1000], 8)],
               {"general.alignment": 32, "llama.block_count": 1})
    model = read_gguf(path)
    sizes = {t.name: (t.type_name, t.n_bytes) for t in model.tensors}
    assert sizes == {
        "token_embd.weight": ("Q4_K", 512 * 1000 // 256 * 144),
        "blk.0.attn_q.weight": ("Q6_K", 512 * 512 // 256 * 210),
        "blk.0.attn_norm.weight": ("F32", 512 * 4),
        "output.weight": ("Q8_0", 512 * 1000 // 32 * 34),
    }
    assert model.metadata["llama.block_count"] == 1 and "tokenizer.ggml.tokens" not in model.metadata
    assert model.data_offset % 32 == 0 and model.data_offset >= path.stat().st_size


def test_not_a_gguf_file_is_named_in_the_error(tmp_path):
    bad = tmp_path / "weights.bin"
    bad.write_bytes(b"PK\x03\x04 not a model")
    with pytest.raises(GGUFError, match=r"weights.bin: not a GGUF file"):
        read_gguf(bad)
    cut = tmp_path / "cut.gguf"
    cut.write_bytes(b"GGUF" + struct.pack("<I", 3) + b"\x01")
    with pytest.raises(GGUFError, match=r"cut.gguf: truncated GGUF header"):
        read_gguf(cut)


def _model(*tensors: tuple[str, int]) -> GGUFModel:
    return GGUFModel(Path("x.gguf"), tuple(Tensor(n, "Q8_0", 0, b) for n, b in tensors), {})


def test_embedding_table_is_gathered_not_streamed_unless_it_is_also_the_output_projection():
    untied = _model(("token_embd.weight", 100), ("blk.0.ffn_up.weight", 40), ("output.weight", 100))
    assert untied.streamed_bytes() == 140
    tied = _model(("token_embd.weight", 100), ("blk.0.ffn_up.weight", 40))
    assert tied.streamed_bytes() == 140  # no output.weight: the output matmul reads the table in full


def test_kv_bytes_per_position_follow_the_attention_shape():
    model = GGUFModel(Path("x"), (), {"general.architecture": "qwen2", "qwen2.block_count": 28,
                                      "qwen2.attention.head_count": 12, "qwen2.attention.head_count_kv": 2,
                                      "qwen2.embedding_length": 1536})
    assert model.kv_bytes_per_position() == 2 * 28 * 2 * 128 * 2  # K and V, f16


def test_bandwidth_probe_reports_one_finite_rate_per_repeat():
    rates = read_bandwidth(np.ones(1 << 20, dtype=np.uint64), threads=2, repeats=3)
    assert len(rates) == 3 and all(math.isfinite(r) and r > 0.1 for r in rates)


def _installed(name: str) -> Path:
    from m2hri_edge.models import ModelNotInstalledError, resolve

    try:
        return resolve(name)
    except ModelNotInstalledError:
        pytest.skip(f"model {name} is not installed: run `m2hri models install {name}`")


def test_real_gguf_tensors_account_for_the_whole_file():
    path = _installed("smollm2-135m-instruct-q4_1")
    model = read_gguf(path)
    assert model.metadata["general.architecture"] == "llama" and len(model.tensors) > 100
    data = path.stat().st_size - model.data_offset
    total = sum(t.n_bytes for t in model.tensors)
    # each tensor's data is padded to the alignment, nothing else is in the data section
    assert 0 <= data - total < 32 * len(model.tensors)
    assert model.tensor("output.weight") is None and model.streamed_bytes() == total


@pytest.mark.model
@pytest.mark.slow
def test_bench_roofline_command_writes_the_ratio_and_the_machine(tmp_path):
    _installed("smollm2-135m-instruct-q4_1")
    out = tmp_path / "roofline.json"
    cmd = [
        sys.executable,
        "-m",
        "m2hri_edge.cli",
        "bench",
        "roofline",
        "--model",
        "smollm2-135m-instruct-q4_1",
        "--buffer-mb",
        "64",
        "--repeats",
        "2",
        "--prompt-tokens",
        "32",
        "--gen-tokens",
        "8",
        "--json",
        str(out),
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(out.read_text())
    entry = report["models"]["smollm2-135m-instruct-q4_1"]
    assert entry["roofline_tok_s"] == pytest.approx(
        report["bandwidth_used_GBps"] * 1e9 / entry["bytes_per_token"]
    )
    assert entry["ratio"] == pytest.approx(entry["gen_tok_s"] / entry["roofline_tok_s"])
    # no speed floor: a shared machine decoded at 0.1 tok/s
    assert entry["decode"]["gen_tokens"] == 8 and entry["gen_tok_s"] > 0
    assert report["machine"]["cores"] >= 1 and report["machine"]["cpu"]
    assert "bench roofline" in report["command"]
