"""On an emulated AVX2-only CPU (qemu-user, -cpu Haswell): an AVX2 build runs, an AVX-512 build is refused,
and the onnxruntime embedder (which picks its kernels at run time) gives the host's vectors.

TCG has no AVX-512, so this is the CPU of most laptops and pre-Zen-4 AMD machines. Under qemu-user
/proc/cpuinfo is still the host's; the guard believes CPUID (numpy's table), which sees the emulated CPU.
The AVX2 build is the wheel setup's own build step makes for that set (scripts/llama_build.sh, forced with
M2HRI_CPU_FEATURES=avx2; .ci/run builds it), put first on the path of this checkout's venv.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from m2hri_edge import cpu_features as cf

pytestmark = [pytest.mark.slow, pytest.mark.model]

REPO = Path(__file__).resolve().parents[2]
QEMU = shutil.which("qemu-x86_64")
AVX2 = cf.select(cf.forced_flags("avx2"))


def _cache() -> Path:
    return Path(
        os.environ.get("M2HRI_CACHE")
        or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "m2hri-edge"
    )


def _avx2_wheel() -> Path:
    house = _cache() / "wheels" / f"llama-cpp-python-{cf.LLAMA_VERSION}" / cf.key(AVX2)
    wheels = sorted(house.glob("llama_cpp_python-*.whl"))
    if not wheels:
        pytest.skip(f"no AVX2 build in {house}: M2HRI_CPU_FEATURES=avx2 scripts/llama_build.sh wheel")
    return wheels[0]


def _model() -> Path:
    from m2hri_edge.models import ModelNotInstalledError, resolve

    try:
        return resolve("smollm2-135m-instruct-q4_1")
    except ModelNotInstalledError:
        pytest.skip("m2hri models install smollm2-135m-instruct-q4_1")


def _emulated(code: str, env: dict[str, str], timeout: int = 400) -> subprocess.CompletedProcess[str]:
    if QEMU is None:
        pytest.skip("qemu-x86_64 is not installed (Debian's qemu-user; scripts/setup.sh installs it as root)")
    return subprocess.run([QEMU, "-cpu", "Haswell", sys.executable, "-c", code], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


_GENERATE = """
import sys
from m2hri_edge.backends.base import Message
from m2hri_edge.backends.llama_cpp import LlamaCppChat
chat = LlamaCppChat(sys.argv[1] if len(sys.argv) > 1 else {model!r}, n_ctx=256, n_threads=1)
out = chat.chat([Message("user", "Say hello.")], max_tokens=4)
print("TOKENS", out.completion_tokens)
"""


def test_numpy_sees_the_emulated_cpu():
    env = dict(os.environ)
    done = _emulated("from m2hri_edge import cpu_features as cf; f = cf.cpu_flags();"
                     " print('avx2' in f, 'avx512f' in f)", env, timeout=200)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["True", "False"]


def test_an_avx2_build_generates_on_an_avx2_only_cpu(tmp_path):
    wheel, model = _avx2_wheel(), _model()
    target = tmp_path / "avx2"
    with zipfile.ZipFile(wheel) as z:  # a wheel is a zip of the files it installs
        z.extractall(target)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(target), str(REPO)]), XDG_CACHE_HOME=str(tmp_path))
    done = _emulated(_GENERATE.format(model=str(model)), env)
    assert done.returncode == 0, f"rc {done.returncode}: {done.stderr[-3000:]}"
    assert "TOKENS 4" in done.stdout


def test_an_avx512_build_on_an_avx2_only_cpu_is_a_clear_error_not_sigill(tmp_path):
    probe = cf.probe_build()
    if probe is None or "GGML_AVX512" not in frozenset().union(
        *cf.parse_system_info(probe.system_info).values()
    ):
        pytest.skip("this checkout's llama.cpp is not an AVX-512 build")
    model = _model()
    env = dict(os.environ, PYTHONPATH=str(REPO), XDG_CACHE_HOME=str(tmp_path))
    done = _emulated(_GENERATE.format(model=str(model)), env)
    assert done.returncode not in (-4, 132), "died of SIGILL"
    assert "CpuMismatchError" in done.stderr and "AVX512" in done.stderr and "scripts/setup.sh" in done.stderr
    doctor = _emulated("import sys; from m2hri_edge.cli import main; sys.exit(main(['doctor']))", env)
    assert doctor.returncode == 2, doctor.stdout + doctor.stderr
    assert "AVX512" in doctor.stdout and "lacks" in doctor.stdout


def test_the_onnxruntime_embedder_gives_the_host_vectors_on_an_avx2_only_cpu(tmp_path):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    from m2hri_edge.backends.minilm_numpy import NumpyMiniLMEmbedder
    from m2hri_edge.models import ModelNotInstalledError, resolve

    try:
        path = resolve("all-minilm-l6-v2")
    except ModelNotInstalledError:
        pytest.skip("m2hri models install all-minilm-l6-v2")
    texts = ["Which of you knows the way to the station?", "hello"]
    code = ("import sys, json; from m2hri_edge.backends.minilm_numpy import NumpyMiniLMEmbedder\n"
            f"e = NumpyMiniLMEmbedder({str(path)!r}, runtime='onnxruntime')\n"
            f"print('VEC', json.dumps(e.embed({texts!r}).tolist()))\n")
    done = _emulated(code, dict(os.environ, PYTHONPATH=str(REPO), XDG_CACHE_HOME=str(tmp_path)))
    assert done.returncode == 0, f"rc {done.returncode}: {done.stderr[-3000:]}"
    got = np.array(json.loads(done.stdout.split("VEC", 1)[1]))
    assert np.allclose(got, NumpyMiniLMEmbedder(path).embed(texts), atol=1e-4)
