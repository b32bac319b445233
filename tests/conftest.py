"""Shared fixtures. The library cache goes to a per-session temporary folder."""

import os

import pytest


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
