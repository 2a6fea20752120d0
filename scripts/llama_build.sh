#!/usr/bin/env bash
# llama-cpp-python built for the instruction sets of the CPU it will run on, never AMX.
#
# Sourced by setup.sh (install_llama), or run on its own:
#   scripts/llama_build.sh wheel     builds (or finds) the wheel for the chosen set and prints its path
#   scripts/llama_build.sh install   installs it into $VENV unless the installed build already fits
# The set is this CPU's (m2hri_edge/cpu_features.py reads /proc/cpuinfo and CPUID), or forced with
# M2HRI_CPU_FEATURES=avx2|avx512|x86-64|flag,flag... for another CPU; M2HRI_LLAMA_BUILD=portable builds
# every CPU variant with run-time dispatch instead (the Docker image), and removes the AMX ones.
# Wheels are kept per set under $M2HRI_CACHE/wheels, never in pip's cache, whose key ignores CMAKE_ARGS.
set -euo pipefail
LLAMA_VERSION=0.3.36
VENV=${VENV:-.venv}
M2HRI_CACHE=${M2HRI_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/m2hri-edge}

_llama_py() { "$VENV/bin/python" "$@"; }

llama_key() {
  if [ "${M2HRI_LLAMA_BUILD:-}" = portable ]; then echo "$(uname -m)-portable"; else
    _llama_py -m m2hri_edge.cpu_features key; fi
}

llama_wheelhouse() {
  if [ "${M2HRI_LLAMA_BUILD:-}" = portable ]; then
    # the variants install into GGML_BACKEND_DIR, beside the venv, not into the wheel: never kept
    echo "${TMPDIR:-/tmp}/m2hri-llama-portable.$$"
  else
    echo "$M2HRI_CACHE/wheels/llama-cpp-python-$LLAMA_VERSION/$(llama_key)"
  fi
}

_llama_cmake_args() {
  if [ "${M2HRI_LLAMA_BUILD:-}" = portable ]; then
    # every x86 variant as its own library, the best one picked at run time; found beside libggml
    local site
    site=$(_llama_py -c 'import sysconfig; print(sysconfig.get_paths()["platlib"])')
    echo "-DGGML_NATIVE=OFF -DGGML_BACKEND_DL=ON -DGGML_CPU_ALL_VARIANTS=ON -DGGML_BACKEND_DIR=$site/llama_cpp/lib"
  else
    _llama_py -m m2hri_edge.cpu_features cmake-args
  fi
}

# the wheel for the chosen set: built once per set (6-8 minutes on 2 cores), then reused
llama_wheel() {
  local house wheel tmp
  house=$(llama_wheelhouse)
  wheel=$(ls "$house"/llama_cpp_python-"$LLAMA_VERSION"-*.whl 2>/dev/null | head -n 1 || true)
  if [ -z "$wheel" ]; then
    echo "building llama-cpp-python $LLAMA_VERSION for: $(_llama_describe)" >&2
    echo "  CMAKE_ARGS=$(_llama_cmake_args)" >&2
    tmp="$house.tmp.$$"
    rm -rf "$tmp" && mkdir -p "$tmp"
    CMAKE_BUILD_PARALLEL_LEVEL=${CMAKE_BUILD_PARALLEL_LEVEL:-2} CMAKE_ARGS="$(_llama_cmake_args)" \
      _llama_py -m pip wheel -q --no-deps --no-cache-dir --no-binary llama-cpp-python -w "$tmp" \
      "llama-cpp-python==$LLAMA_VERSION" >&2
    mkdir -p "$house"
    mv "$tmp"/llama_cpp_python-*.whl "$house"/ && rm -rf "$tmp"
    wheel=$(ls "$house"/llama_cpp_python-"$LLAMA_VERSION"-*.whl | head -n 1)
  fi
  echo "$wheel"
}

_llama_describe() {
  if [ "${M2HRI_LLAMA_BUILD:-}" = portable ]; then echo "every x86-64 variant, dispatched at run time, AMX left out"
  else _llama_py -m m2hri_edge.cpu_features select; fi
}

# removes the variants that would pick AMX kernels (VMs advertise AMX and forbid it)
_llama_drop_amx() {
  local lib
  lib=$(_llama_py -c 'import importlib.util, pathlib; print(pathlib.Path(importlib.util.find_spec("llama_cpp").origin).parent / "lib")')
  rm -f "$lib"/libggml-cpu-sapphirerapids.so
}

install_llama() {
  echo "instruction sets: $(_llama_describe)" >&2
  if _llama_py -c 'import llama_cpp' 2>/dev/null; then
    if [ "${M2HRI_LLAMA_BUILD:-}" = portable ] || _llama_py -m m2hri_edge.cpu_features check >&2; then
      return 0
    fi
    echo "the installed llama-cpp-python does not fit; replacing it" >&2
  fi
  local wheel
  wheel=$(llama_wheel)
  _llama_py -m pip uninstall -q -y llama-cpp-python >/dev/null 2>&1 || true
  _llama_py -m pip install -q --no-cache-dir "$wheel"
  if [ "${M2HRI_LLAMA_BUILD:-}" = portable ]; then _llama_drop_amx; rm -rf "$(llama_wheelhouse)"; fi
  _llama_py -m m2hri_edge.cpu_features check >&2 || [ "${M2HRI_LLAMA_BUILD:-}" = portable ]
}

if [ "${BASH_SOURCE[0]}" = "$0" ]; then
  cd "$(dirname "$0")/.."
  case "${1:-}" in
    wheel) llama_wheel ;;
    install) install_llama ;;
    *) echo "usage: scripts/llama_build.sh wheel|install" >&2; exit 2 ;;
  esac
fi
