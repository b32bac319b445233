#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the workbench's main job on the embedded default:
# synthesise the demo broadcast scene from the bundled motion library, run the whole
# pipeline (CVH, tracks, matching, judge), print Table 1 and write the figures into
# out/demo (index.md says what each is). Extra arguments go to `workbench demo`.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
.venv/bin/workbench demo out/demo "$@"
