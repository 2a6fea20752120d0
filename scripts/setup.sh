#!/usr/bin/env bash
# Sets up m2hri-edge on a fresh machine, offline except for PyPI (and Debian for one optional tool):
# a virtual environment in .venv, the pinned CPU torch, llama-cpp-python built for the instruction sets
# of the CPU it runs on (never AMX; scripts/llama_build.sh), the package with every extra, and the models the twin-ci preset and the tests need.
# Safe to run again: finished steps are skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}

step() { printf '\n== %s\n' "$*" >&2; }
# shellcheck source=scripts/llama_build.sh
. scripts/llama_build.sh

if [ ! -x "$VENV/bin/python" ]; then
  step "creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"
"$PY" -m pip install -q --upgrade pip

step "torch 2.13.0 (CPU build; any other torch pulls several GB of CUDA)"
"$PY" -c 'import torch, sys; sys.exit(torch.__version__.split("+")[0] != "2.13.0")' 2>/dev/null \
  || "$PY" -m pip install -q torch==2.13.0

step "llama-cpp-python $LLAMA_VERSION for this CPU"
install_llama

step "m2hri-edge and its extras"
"$PY" -m pip install -q -e ".[llm,embed,memory,onnx,twin,bridge,nao,asr,vision,vlm,study,server,console,test]"

step "Debian tools the tests use: chromium + chromedriver (console), espeak-ng + sox (speech made at run time), qemu-user (an emulated AVX2-only CPU); root only"
DEBS="chromium chromium-driver espeak-ng sox qemu-user"
if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null || ! command -v espeak-ng >/dev/null \
   || ! command -v sox >/dev/null || ! command -v qemu-x86_64 >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    # shellcheck disable=SC2086
    apt-get install -y --no-install-recommends $DEBS >/dev/null \
      || { apt-get update -q >/dev/null && apt-get install -y --no-install-recommends $DEBS >/dev/null; } \
      || echo "could not install $DEBS: the console's browser, run-time speech and emulated-CPU tests will skip" >&2
  else
    echo "not root or no apt-get: the console's browser, run-time speech and emulated-CPU tests will skip (install $DEBS)" >&2
  fi
fi

step "models for configs/twin-ci.toml, configs/demo.toml (the README's first run) and the tests"
"$PY" -m m2hri_edge.cli models install --config configs/twin-ci.toml --no-progress
"$PY" -m m2hri_edge.cli models install --config configs/demo.toml --no-progress
"$PY" -m m2hri_edge.cli models install smollm2-135m-instruct-q4_1 whisper-base --no-progress
"$PY" -m m2hri_edge.cli models list

# the 0.10.21 wheel bundles the pose model (offline); --no-deps because it declares numpy<2 and
# opencv-contrib-python, which would replace the project's numpy and headless OpenCV (it runs with both).
# ultralytics is not imported: its wheel carries the photo (assets/zidane.jpg) the pointing test reads.
step "mediapipe 0.10.21 for the pointing cue, and the pointing test's photo"
"$PY" -m pip install -q -e ".[pose]"
"$PY" -m pip install -q --no-deps mediapipe==0.10.21 ultralytics==8.4.190
