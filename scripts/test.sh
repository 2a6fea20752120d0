#!/usr/bin/env bash
# The test command of the README: sets up what is missing, lints and type-checks the code (ruff and
# mypy, configured in pyproject), then runs the whole suite (the `hardware` marker, tests that need a
# real NAO, is excluded by pyproject's addopts). Any lint or type error fails the run before pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
.venv/bin/python -m ruff check .
.venv/bin/python -m mypy
exec .venv/bin/python -m pytest "$@"
