"""Benchmark of the dashboard: time from a frame step until every panel shows the new frame's content.

    python bench/dashboard.py [SESSION] [--steps 10] [--play 4] [--json]

The measurement is :mod:`workbench.dashboard.measure` (``python -m workbench.dashboard.measure
SESSION --json``; see there what is timed: pixels and picture data, never attributes). Without
``SESSION`` it is run on the dashboard's demo session (:func:`make_demo_session`, 30 frames, the
real matching) made in a temporary folder. There is no peer to compare against (no
``speedup_vs``). The box is shared: compare figures within one run.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.dashboard.measure import main as measure_main  # noqa: E402


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and not argv[0].startswith("-"):
        return measure_main(argv)
    with tempfile.TemporaryDirectory(prefix="bench-dashboard-") as tmp:
        from workbench.dashboard.demo import make_demo_session

        session = Path(tmp) / "demo"
        make_demo_session(session, n_frames=30)
        return measure_main([str(session), "--in-place", *argv])


if __name__ == "__main__":
    sys.exit(main())
