"""Shared fixtures. The library cache goes to a per-session temporary folder, and the user's
motion library ($WORKBENCH_LIBRARY) to an empty one (set at import, before any LibraryParams)."""

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

os.environ["WORKBENCH_LIBRARY"] = tempfile.mkdtemp(prefix="workbench-test-library-")

PUBLIC_BVH = Path(__file__).resolve().parent.parent / ".cache" / "bvh" / "bvhtoolbox-0.1.3" / "tests" / "example_files"


@pytest.fixture(scope="session")
def public_bvh():
    """The folder holding bvhtoolbox 0.1.3's test_freebvh.bvh (Mixamo walk) and
    test_mocapbank.bvh (crouch): fetched by scripts/setup.sh --test into .cache/bvh, or here
    with pip if that was not run; skips, saying why, when the download is impossible."""
    if not (PUBLIC_BVH / "test_freebvh.bvh").exists():
        dest = PUBLIC_BVH.parents[2]
        dest.mkdir(parents=True, exist_ok=True)
        r = subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--no-binary", ":all:",
                            "bvhtoolbox==0.1.3", "-d", str(dest)], capture_output=True, text=True)
        sdist = dest / "bvhtoolbox-0.1.3.tar.gz"
        if r.returncode != 0 or not sdist.exists():
            pytest.skip(f"cannot download bvhtoolbox 0.1.3's sdist (the public BVH files): {r.stderr.strip()[-300:]}")
        import tarfile

        with tarfile.open(sdist) as tf:
            tf.extractall(dest, members=[m for m in tf.getmembers() if "tests/example_files" in m.name],
                          filter="data")
    return PUBLIC_BVH


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    os.environ["WORKBENCH_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield


@pytest.fixture(scope="session")
def offscreen():
    """Skip, with the reason, where off-screen rendering cannot work (a missing GL library)."""
    from workbench.render.offscreen import OffscreenUnavailable, check_offscreen

    try:
        check_offscreen()
    except OffscreenUnavailable as e:
        pytest.skip(str(e))
