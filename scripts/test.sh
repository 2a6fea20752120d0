#!/usr/bin/env bash
# The test command of the README: sets up what is missing, then runs the whole suite (the
# `hardware` marker, tests that need a real NAO, is excluded by pyproject's addopts).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
exec .venv/bin/python -m pytest "$@"
