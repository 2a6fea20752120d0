"""Which llama.cpp build fits this CPU: the build options setup.sh picks, and the guard before a GGUF loads.

llama.cpp compiled with an instruction set the CPU lacks dies with SIGILL, without a message, when the
first model loads. So setup.sh turns each GGML option on only where the CPU has the instruction set,
keys the built wheel by that set, and every process checks the installed build against the CPU before
it loads a model (:func:`ensure_build_fits`). AMX is never turned on: VMs advertise it and forbid it.

This module needs only the standard library (numpy when present), so setup.sh runs it before anything
is installed::

    python3 -m m2hri_edge.cpu_features select          # the chosen set, for a person
    python3 -m m2hri_edge.cpu_features cmake-args      # CMAKE_ARGS for llama-cpp-python
    python3 -m m2hri_edge.cpu_features key             # the wheelhouse key of the chosen set
    python3 -m m2hri_edge.cpu_features check           # exit 0 if the installed build fits, else 2
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import signal
import subprocess
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

# GGML option -> the /proc/cpuinfo flags it needs (GGML_AVX512 compiles with -mavx512f/cd/vl/dq/bw)
GGML_OPTIONS: dict[str, tuple[str, ...]] = {
    "GGML_SSE42": ("sse4_2",),
    "GGML_AVX": ("avx",),
    "GGML_AVX2": ("avx2",),
    "GGML_FMA": ("fma",),
    "GGML_F16C": ("f16c",),
    "GGML_BMI2": ("bmi2",),
    "GGML_AVX_VNNI": ("avx_vnni",),
    "GGML_AVX512": ("avx512f", "avx512cd", "avx512vl", "avx512dq", "avx512bw"),
    "GGML_AVX512_VBMI": ("avx512vbmi",),
    "GGML_AVX512_VNNI": ("avx512_vnni",),
    "GGML_AVX512_BF16": ("avx512_bf16",),
}
# never on, whatever the CPU says
FORBIDDEN = ("GGML_AMX_TILE", "GGML_AMX_INT8", "GGML_AMX_BF16")
# an option is only useful with the ones it builds on (ggml's own variants nest the same way)
_NEEDS = {
    "GGML_AVX2": ("GGML_AVX",),
    "GGML_FMA": ("GGML_AVX",),
    "GGML_F16C": ("GGML_AVX",),
    "GGML_AVX_VNNI": ("GGML_AVX2",),
    "GGML_AVX512": ("GGML_AVX2", "GGML_FMA", "GGML_F16C"),
    "GGML_AVX512_VBMI": ("GGML_AVX512",),
    "GGML_AVX512_VNNI": ("GGML_AVX512",),
    "GGML_AVX512_BF16": ("GGML_AVX512",),
}
# what llama_print_system_info() names -> the GGML option that compiled it in
SYSTEM_INFO_NAMES = {
    "AVX": "GGML_AVX", "AVX2": "GGML_AVX2", "FMA": "GGML_FMA", "F16C": "GGML_F16C", "BMI2": "GGML_BMI2",
    "AVX_VNNI": "GGML_AVX_VNNI", "AVX512": "GGML_AVX512", "AVX512_VBMI": "GGML_AVX512_VBMI",
    "AVX512_VNNI": "GGML_AVX512_VNNI", "AVX512_BF16": "GGML_AVX512_BF16", "AMX_INT8": "GGML_AMX_INT8",
}
# numpy's CPUID table (it also asks the OS, with XGETBV, whether the registers may be used) -> cpuinfo flags
_NUMPY_NAMES = {
    "SSE42": ("sse4_2",), "AVX": ("avx",), "AVX2": ("avx2",), "FMA3": ("fma",), "F16C": ("f16c",),
    "AVX512F": ("avx512f",), "AVX512CD": ("avx512cd",), "AVX512VL": ("avx512vl",),
    "AVX512DQ": ("avx512dq",), "AVX512BW": ("avx512bw",), "AVX512VBMI": ("avx512vbmi",),
    "AVX512VNNI": ("avx512_vnni",), "AVX512_CLX": ("avx512_vnni",), "AVX512_CNL": ("avx512vbmi",),
}
# named sets for M2HRI_CPU_FEATURES: a build for a CPU other than this one (an image, a test)
PROFILES: dict[str, tuple[str, ...]] = {
    "x86-64": ("sse4_2",),
    "avx2": ("sse4_2", "avx", "avx2", "fma", "f16c", "bmi2"),
    "avx512": ("sse4_2", "avx", "avx2", "fma", "f16c", "bmi2", "avx512f", "avx512cd", "avx512vl",
               "avx512dq", "avx512bw", "avx512vbmi", "avx512_vnni", "avx512_bf16"),
}
FORCE_ENV = "M2HRI_CPU_FEATURES"
LLAMA_VERSION = "0.3.36"


class CpuMismatchError(RuntimeError):
    """The installed llama.cpp uses instruction sets this CPU lacks; the message says how to fix it."""


def parse_cpuinfo(text: str) -> frozenset[str] | None:
    """The ``flags`` of the first processor in /proc/cpuinfo text; None when there is no flags line."""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            return frozenset(value.split())
    return None


def _numpy_cpu_table() -> Mapping[str, bool] | None:
    try:
        # numpy >= 2; the module is private, so absent from numpy's stubs
        from numpy._core import _multiarray_umath as umath  # type: ignore[attr-defined]
    except ImportError:
        try:
            from numpy.core import _multiarray_umath as umath
        except ImportError:
            return None
    table = getattr(umath, "__cpu_features__", None)
    return table if isinstance(table, Mapping) else None


def cpu_flags(cpuinfo: str | None = None, cpuid: Mapping[str, bool] | None = None) -> frozenset[str] | None:
    """The instruction sets this CPU offers, as cpuinfo flag names; None where they cannot be read
    (not x86 Linux).

    /proc/cpuinfo lists what the host CPU has; under an emulator (qemu-user) or a VM that hides features
    it can list more than the process may use, so what CPUID (through numpy's table) says is absent wins.
    """
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text(errors="replace")
        except OSError:
            cpuinfo = ""
    flags = parse_cpuinfo(cpuinfo)
    if flags is None:
        return None
    table = _numpy_cpu_table() if cpuid is None else cpuid
    if not table:
        return flags
    absent = {
        flag for name, names in _NUMPY_NAMES.items() if name in table and not table[name] for flag in names
    }
    return frozenset(flags - absent)


def forced_flags(value: str) -> frozenset[str]:
    """``M2HRI_CPU_FEATURES``: a profile name (x86-64, avx2, avx512) or cpuinfo flags separated by commas."""
    value = value.strip()
    if value in PROFILES:
        return frozenset(PROFILES[value])
    flags = frozenset(f.strip() for f in value.replace(" ", ",").split(",") if f.strip())
    unknown = flags - {f for names in GGML_OPTIONS.values() for f in names}
    if not flags or unknown:
        raise ValueError(
            f"{FORCE_ENV}={value!r}: not a profile ({', '.join(PROFILES)}) or a list of known flags"
            + (f"; unknown: {', '.join(sorted(unknown))}" if unknown else "")
        )
    return flags


def select(flags: Iterable[str]) -> dict[str, bool]:
    """GGML option -> on/off for a CPU with these flags: on only where every flag it needs is there."""
    have = set(flags)
    chosen = {opt: all(f in have for f in needs) for opt, needs in GGML_OPTIONS.items()}
    for opt in GGML_OPTIONS:  # in order, so a dependency is settled before what builds on it
        chosen[opt] = chosen[opt] and all(chosen[dep] for dep in _NEEDS.get(opt, ()))
    return chosen


def cmake_args(chosen: Mapping[str, bool]) -> str:
    """CMAKE_ARGS for llama-cpp-python: no -march=native, each option explicit, AMX off."""
    parts = ["-DGGML_NATIVE=OFF"] + [f"-D{opt}={'ON' if on else 'OFF'}" for opt, on in chosen.items()]
    return " ".join(parts + [f"-D{opt}=OFF" for opt in FORBIDDEN])


def key(chosen: Mapping[str, bool]) -> str:
    """A short name of the set, to keep wheels built for different CPUs apart."""
    names = [opt.removeprefix("GGML_").lower() for opt, on in chosen.items() if on]
    return f"{platform.machine().lower()}-" + ("-".join(names) or "baseline")


def chosen_options(env: Mapping[str, str] | None = None) -> dict[str, bool] | None:
    """The set setup.sh builds: forced by M2HRI_CPU_FEATURES,
    else this CPU's; None: the default build (not x86)."""
    env = os.environ if env is None else env
    if env.get(FORCE_ENV):
        return select(forced_flags(env[FORCE_ENV]))
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return None
    flags = cpu_flags()
    return None if flags is None else select(flags)


def parse_system_info(text: str) -> dict[str, frozenset[str]]:
    """``llama_print_system_info()`` -> backend name -> the GGML options its features say were compiled in."""
    backends: dict[str, frozenset[str]] = {}
    name = ""
    for field in text.split("|"):
        field = field.strip()
        if " : " in field or field.endswith(" :"):
            name, _, field = field.partition(" : ")
            name = name.strip()
            backends.setdefault(name, frozenset())
        feature, _, value = field.partition("=")
        option = SYSTEM_INFO_NAMES.get(feature.strip())
        if name and option and value.strip() == "1":
            backends[name] = backends[name] | {option}
    return backends


def missing(build: Iterable[str], flags: Iterable[str]) -> list[str]:
    """The build's GGML options this CPU cannot run (AMX always counts as missing)."""
    usable = select(flags)
    return sorted(opt for opt in build if not usable.get(opt, False))


@dataclass(frozen=True)
class BuildProbe:
    """What a child process saw of the installed llama.cpp."""

    system_info: str
    library: str
    died_of: str = ""  # a signal name when the child died


def _library_dir() -> Path | None:
    import importlib.util

    spec = importlib.util.find_spec("llama_cpp")
    if spec is None or not spec.origin:
        return None
    return Path(spec.origin).parent


def _stamp(lib_dir: Path) -> str:
    parts = []
    for path in sorted(lib_dir.rglob("*.so*")) + sorted(lib_dir.rglob("*.dylib")):
        st = path.stat()
        parts.append(f"{path.name}:{st.st_size}:{st.st_mtime_ns}")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def _cache_file(stamp: str) -> Path:
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "m2hri-edge" / f"llama-build-{stamp}.json"


_PROBE = (
    "import sys, llama_cpp; llama_cpp.llama_backend_init(); "
    "sys.stdout.write(llama_cpp.llama_print_system_info().decode())"
)


def probe_build(python: str | None = None, use_cache: bool = True) -> BuildProbe | None:
    """Reads the installed build's features in a child process (a SIGILL there is reported, not suffered).

    The answer depends only on the library files, so it is cached by their sizes and times; None when
    llama-cpp-python is not installed.
    """
    lib_dir = _library_dir()
    if lib_dir is None:
        return None
    stamp = _stamp(lib_dir)
    cache = _cache_file(stamp)
    if use_cache:
        try:
            data = json.loads(cache.read_text())
            return BuildProbe(data["system_info"], str(lib_dir))
        except (OSError, ValueError, KeyError):
            pass
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    done = subprocess.run([python or sys.executable, "-c", _PROBE], capture_output=True, text=True,
                          timeout=120, env=env)
    if done.returncode < 0:
        return BuildProbe("", str(lib_dir), died_of=signal.Signals(-done.returncode).name)
    if done.returncode != 0:
        return BuildProbe("", str(lib_dir), died_of=f"exit {done.returncode}: {done.stderr.strip()[-300:]}")
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"system_info": done.stdout, "library": str(lib_dir)}))
        os.replace(tmp, cache)
    except OSError:
        pass  # a read-only home only costs the probe again next time
    return BuildProbe(done.stdout, str(lib_dir))


FIX_COMMAND = "scripts/setup.sh  (it rebuilds llama-cpp-python for this CPU)"


def fit_report(probe: BuildProbe, flags: frozenset[str] | None) -> tuple[bool, str]:
    """(fits, a person's account): the build's instruction sets against the CPU's."""
    if probe.died_of:
        return False, (f"llama.cpp in {probe.library} cannot run on this CPU: loading it died with "
                       f"{probe.died_of}. Fix: {FIX_COMMAND}")
    backends = parse_system_info(probe.system_info)
    build = frozenset().union(*backends.values()) if backends else frozenset()
    shown = ", ".join(o.removeprefix("GGML_") for o in sorted(build)) or "none beyond the baseline"
    if flags is None:
        return (
            True,
            f"llama.cpp build: {shown}; this CPU's instruction sets cannot be read here (not x86 Linux)",
        )
    lacking = missing(build, flags)
    cpu = ", ".join(o.removeprefix("GGML_") for o, on in select(flags).items() if on) or "baseline"
    if lacking:
        names = ", ".join(o.removeprefix("GGML_") for o in lacking)
        return False, (f"llama.cpp in {probe.library} was built for instruction sets this CPU lacks: {names} "
                       f"(build: {shown}; this CPU: {cpu}). Loading a model would die with SIGILL. "
                       f"Fix: {FIX_COMMAND}")
    return True, f"llama.cpp build: {shown}; this CPU: {cpu}; fits"


_checked: str | None = None


def ensure_build_fits() -> None:
    """Raises :class:`CpuMismatchError` unless the installed llama.cpp can run here; once per process."""
    global _checked
    if _checked is not None:
        return
    probe = probe_build()
    if probe is None:
        return  # not installed: the backend says so itself
    ok, report = fit_report(probe, cpu_flags())
    if not ok:
        raise CpuMismatchError(report)
    _checked = report


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``m2hri doctor``."""
    p = subparsers.add_parser("doctor", help="does the installed llama.cpp fit this CPU (instruction sets)")
    p.set_defaults(func=_cmd_doctor)


def _cmd_doctor(args: argparse.Namespace) -> int:
    flags = cpu_flags()
    print(f"machine: {platform.machine()}; CPU instruction sets: "
          + (" ".join(o.removeprefix("GGML_") for o, on in select(flags).items() if on) if flags is not None
             else "cannot be read here"))
    probe = probe_build(use_cache=False)
    if probe is None:
        print("llama-cpp-python: not installed (scripts/setup.sh installs it)")
        return 2
    ok, report = fit_report(probe, flags)
    print(report)
    return 0 if ok else 2


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m m2hri_edge.cpu_features", description=__doc__.split("\n")[0]
    )
    parser.add_argument("action", choices=("select", "cmake-args", "key", "check"))
    args = parser.parse_args(argv)
    try:
        chosen = chosen_options()
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.action == "check":
        probe = probe_build(use_cache=False)
        if probe is None:
            print("llama-cpp-python is not installed", file=sys.stderr)
            return 1
        flags = cpu_flags() if not os.environ.get(FORCE_ENV) else forced_flags(os.environ[FORCE_ENV])
        ok, report = fit_report(probe, flags)
        built = frozenset().union(*parse_system_info(probe.system_info).values()) if ok else frozenset()
        wanted = frozenset(o for o, on in (chosen or {}).items() if on and o in SYSTEM_INFO_NAMES.values())
        same = chosen is None or built == wanted
        print(report + ("" if same or not ok else "; built for another set than the chosen one"))
        return 0 if ok and same else 2
    if chosen is None:
        print({"select": "default build (not x86-64, or no CPU flags to read)", "cmake-args": "",
               "key": f"{platform.machine().lower()}-default"}[args.action])
        return 0
    if args.action == "select":
        on = [o.removeprefix("GGML_") for o, v in chosen.items() if v]
        print(
            " ".join(on)
            + (" (forced by " + FORCE_ENV + ")" if os.environ.get(FORCE_ENV) else "")
            + "; AMX off"
        )
    else:
        print(cmake_args(chosen) if args.action == "cmake-args" else key(chosen))
    return 0


if __name__ == "__main__":
    sys.exit(main())
