#!/usr/bin/env bash
# Set up (scripts/setup.sh --test), lint, and run the whole test suite, listing the 15 slowest steps.
# Extra arguments go to pytest (e.g. -m 'not slow and not browser' for a quick run).
# pytest's exit status is passed on: 5 (no tests collected) fails like any other error.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh --test
# lint and import order first (pyproject.toml [tool.ruff]): a finding fails the command.
.venv/bin/python -m ruff check workbench tests bench
exec .venv/bin/python -m pytest --durations=15 "$@"
