#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the workbench's main job on the embedded default.
# Until the full synthetic-broadcast demo lands, the main job is the motion library:
# its catalogue and the gait self-similarity figures. Extra arguments go to `workbench library`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
.venv/bin/workbench library --selfsim walk run jog --out out/library "$@"
