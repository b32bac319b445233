#!/usr/bin/env bash
# Set up (scripts/setup.sh --test) and run the whole test suite. Extra arguments go to pytest.
# pytest's exit status is passed on: 5 (no tests collected) fails like any other error.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh --test
exec .venv/bin/python -m pytest "$@"
