"""Which llama.cpp build a CPU gets, and the guard that stops a build for another CPU before it loads."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from m2hri_edge import cpu_features as cf

CPUINFO = Path(__file__).parent / "data" / "cpuinfo"
AVX512_INFO = (
    "CPU : SSE3 = 1 | SSSE3 = 1 | AVX = 1 | AVX2 = 1 | F16C = 1 | FMA = 1 | BMI2 = 1 | AVX512 = 1 | "
    "AVX512_VBMI = 1 | AVX512_VNNI = 1 | AVX512_BF16 = 1 | LLAMAFILE = 1 | OPENMP = 1 | REPACK = 1 | "
)
AVX2_INFO = (
    "CPU : SSE3 = 1 | SSSE3 = 1 | AVX = 1 | AVX2 = 1 | F16C = 1 | FMA = 1 | BMI2 = 1 | LLAMAFILE = 1 | "
    "OPENMP = 1 | REPACK = 1 | "
)


def _flags(name: str) -> frozenset[str]:
    flags = cf.parse_cpuinfo((CPUINFO / name).read_text())
    assert flags is not None
    return flags


def _on(chosen: dict[str, bool]) -> set[str]:
    return {opt for opt, on in chosen.items() if on}


def test_an_avx2_only_amd_gets_no_avx512():
    chosen = cf.select(_flags("amd-epyc-zen2-avx2.txt"))
    assert _on(chosen) == {"GGML_SSE42", "GGML_AVX", "GGML_AVX2", "GGML_FMA", "GGML_F16C", "GGML_BMI2"}
    args = cf.cmake_args(chosen)
    assert "-DGGML_AVX512=OFF" in args and "-DGGML_AVX2=ON" in args and "-DGGML_NATIVE=OFF" in args


def test_an_amx_advertising_intel_gets_avx512_and_never_amx():
    chosen = cf.select(_flags("intel-sapphire-rapids-amx.txt"))
    assert {
        "GGML_AVX512",
        "GGML_AVX512_VBMI",
        "GGML_AVX512_VNNI",
        "GGML_AVX512_BF16",
        "GGML_AVX_VNNI",
    } <= _on(chosen)
    args = cf.cmake_args(chosen)
    for amx in cf.FORBIDDEN:
        assert f"-D{amx}=OFF" in args and f"-D{amx}=ON" not in args


def test_a_cpu_without_avx2_gets_avx_only():
    chosen = cf.select(_flags("intel-sandy-bridge-no-avx2.txt"))
    assert _on(chosen) == {"GGML_SSE42", "GGML_AVX"}


def test_an_option_is_never_on_without_what_it_builds_on():
    # avx512f without avx2 (no real CPU, but a VM can mask oddly): AVX512 must stay off
    chosen = cf.select({"avx", "avx512f", "avx512cd", "avx512vl", "avx512dq", "avx512bw", "avx512_vnni"})
    assert not chosen["GGML_AVX512"] and not chosen["GGML_AVX512_VNNI"]


def test_arm_has_no_x86_flags_line():
    assert cf.parse_cpuinfo((CPUINFO / "arm64-graviton.txt").read_text()) is None


def test_sets_are_keyed_apart():
    keys = {cf.key(cf.select(_flags(n))) for n in
            ("amd-epyc-zen2-avx2.txt", "intel-sapphire-rapids-amx.txt", "intel-sandy-bridge-no-avx2.txt")}
    assert len(keys) == 3


def test_what_cpuid_denies_wins_over_cpuinfo():
    # qemu-user shows the host's /proc/cpuinfo, while CPUID (numpy's table) sees the emulated CPU
    host = (CPUINFO / "intel-sapphire-rapids-amx.txt").read_text()
    emulated = {"AVX": True, "AVX2": True, "FMA3": True, "F16C": True, "AVX512F": False, "AVX512CD": False,
                "AVX512VL": False, "AVX512BW": False, "AVX512DQ": False, "AVX512VNNI": False}
    flags = cf.cpu_flags(host, emulated)
    assert flags is not None and "avx2" in flags and "avx512f" not in flags
    assert not cf.select(flags)["GGML_AVX512"]


def test_forced_profiles_and_bad_values():
    assert not cf.select(cf.forced_flags("avx2"))["GGML_AVX512"]
    assert cf.select(cf.forced_flags("avx512"))["GGML_AVX512_BF16"]
    with pytest.raises(ValueError, match="M2HRI_CPU_FEATURES.*unknown: sse9"):
        cf.forced_flags("avx,sse9")


def test_system_info_is_read_per_backend():
    info = cf.parse_system_info(AVX512_INFO + "BLAS : ACCELERATE = 1 | ")
    assert "GGML_AVX512_BF16" in info["CPU"] and "GGML_AVX2" in info["CPU"]
    assert info["BLAS"] == frozenset()
    assert "GGML_AVX512" not in cf.parse_system_info(AVX2_INFO)["CPU"]


def test_an_avx512_build_on_an_avx2_cpu_is_refused_with_the_fix():
    ok, report = cf.fit_report(cf.BuildProbe(AVX512_INFO, "/x/llama_cpp"), _flags("amd-epyc-zen2-avx2.txt"))
    assert not ok
    assert "AVX512" in report and "AVX512_BF16" in report and "scripts/setup.sh" in report
    ok, report = cf.fit_report(cf.BuildProbe(AVX2_INFO, "/x/llama_cpp"), _flags("amd-epyc-zen2-avx2.txt"))
    assert ok and "fits" in report


def test_amx_in_a_build_never_fits():
    info = AVX512_INFO + "AMX_INT8 = 1 | "
    ok, report = cf.fit_report(cf.BuildProbe(info, "/x"), _flags("intel-sapphire-rapids-amx.txt"))
    assert not ok and "AMX_INT8" in report


def test_a_child_that_died_of_sigill_is_named():
    ok, report = cf.fit_report(cf.BuildProbe("", "/x/llama_cpp", died_of="SIGILL"), None)
    assert not ok and "SIGILL" in report and "scripts/setup.sh" in report


def test_the_cli_prints_cmake_args_for_a_forced_set():
    env = dict(os.environ, M2HRI_CPU_FEATURES="avx2")
    done = subprocess.run([sys.executable, "-m", "m2hri_edge.cpu_features", "cmake-args"], env=env,
                          capture_output=True, text=True, check=True)
    assert "-DGGML_AVX2=ON" in done.stdout and "-DGGML_AVX512=OFF" in done.stdout
    bad = subprocess.run([sys.executable, "-m", "m2hri_edge.cpu_features", "key"], capture_output=True,
                         text=True, env=dict(os.environ, M2HRI_CPU_FEATURES="nonsense"))
    assert bad.returncode == 2 and "M2HRI_CPU_FEATURES" in bad.stderr and "Traceback" not in bad.stderr


def _poisoned_cache(tmp_path: Path, system_info: str) -> dict[str, str]:
    """A cache home whose recorded build of the installed llama.cpp is ``system_info``."""
    lib = cf._library_dir()
    if lib is None:
        pytest.skip("llama-cpp-python is not installed")
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path))
    cache = tmp_path / "m2hri-edge" / f"llama-build-{cf._stamp(lib)}.json"
    cache.parent.mkdir(parents=True)
    cache.write_text(json.dumps({"system_info": system_info, "library": str(lib)}))
    return env


def test_a_run_whose_build_does_not_fit_stops_with_exit_2_before_any_model_loads(tmp_path):
    # a build that reports AMX never fits any CPU: the real `m2hri run` path must stop, not crash
    env = _poisoned_cache(tmp_path, AVX512_INFO + "AMX_INT8 = 1 | ")
    repo = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-m", "m2hri_edge.cli", "run", "--config", "configs/twin-ci.toml",
                           "--script", "scenarios/demo.yaml", "--runs-dir", str(tmp_path / "run")],
                          cwd=repo, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr[-2000:]
    assert "AMX_INT8" in done.stderr and "scripts/setup.sh" in done.stderr
    assert "Traceback" not in done.stderr


def test_doctor_reports_the_build_and_the_cpu(tmp_path):
    if cf._library_dir() is None:
        pytest.skip("llama-cpp-python is not installed")
    done = subprocess.run([sys.executable, "-m", "m2hri_edge.cli", "doctor"], capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, XDG_CACHE_HOME=str(tmp_path)))
    assert done.returncode == 0, done.stdout + done.stderr
    assert "CPU instruction sets" in done.stdout and "fits" in done.stdout


def test_setup_keeps_each_sets_wheel_apart(tmp_path):
    repo = Path(__file__).resolve().parents[1]
    venv = Path(sys.executable).parents[1]

    def house(features: str) -> str:
        env = dict(os.environ, M2HRI_CPU_FEATURES=features, M2HRI_CACHE=str(tmp_path), VENV=str(venv))
        done = subprocess.run(
            ["bash", "-c", ". scripts/llama_build.sh && llama_wheelhouse"],
            cwd=repo,
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        return done.stdout.strip()

    avx2, avx512 = house("avx2"), house("avx512")
    assert avx2 != avx512
    assert avx2.startswith(str(tmp_path / "wheels" / f"llama-cpp-python-{cf.LLAMA_VERSION}"))
    assert avx2.endswith(cf.key(cf.select(cf.forced_flags("avx2"))))


def test_setup_check_keeps_a_fitting_build_and_asks_to_replace_one_for_another_set():
    probe = cf.probe_build()
    if probe is None:
        pytest.skip("llama-cpp-python is not installed")
    check = [sys.executable, "-m", "m2hri_edge.cpu_features", "check"]
    same = subprocess.run(check, capture_output=True, text=True, timeout=120)
    assert same.returncode == 0 and "fits" in same.stdout, same.stdout + same.stderr
    built = frozenset().union(*cf.parse_system_info(probe.system_info).values())
    other = "x86-64" if "GGML_AVX2" in built else "avx2"  # a set the installed build was not made for
    forced = subprocess.run(check, capture_output=True, text=True, timeout=120,
                            env=dict(os.environ, M2HRI_CPU_FEATURES=other))
    assert forced.returncode == 2, forced.stdout + forced.stderr
    assert "lacks" in forced.stdout or "another set" in forced.stdout
