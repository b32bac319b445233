#!/usr/bin/env bash
# Set up (scripts/setup.sh --test), lint, and run the whole test suite, listing the 15 slowest steps.
# Extra arguments go to pytest (e.g. -m 'not slow and not browser' for a quick run).
# pytest's exit status is passed on: 5 (no tests collected) fails like any other error.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh --test
# lint and import order first (pyproject.toml [tool.ruff]): a finding fails the command.
.venv/bin/python -m ruff check workbench tests bench
# two worker processes (pytest-xdist), whole files to a worker (their module fixtures are built
# once): CI has 2 cores. WORKBENCH_TEST_WORKERS=0 runs in this process; a later -n wins.
exec .venv/bin/python -m pytest -n "${WORKBENCH_TEST_WORKERS:-2}" --dist loadfile --durations=15 "$@"
