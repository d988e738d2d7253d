"""Shared fixtures. Real images come from ../shared/data (never copied into the repository)."""
from __future__ import annotations

import os
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = pathlib.Path(os.environ.get("PADPOSE_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def data_dir() -> pathlib.Path:
    if not DATA.is_dir():
        pytest.skip(f"real test data folder {DATA} is absent (it lives beside the repository as ../shared/data)")
    return DATA


@pytest.fixture(scope="session")
def camera():
    import padpose

    return padpose.camera_preset("rpi_v2_640x480")


@pytest.fixture(scope="session")
def descent20():
    """The real-peer loop tests' rendered descent (test_mavlink_loop.render_descent20), rendered once a session."""
    from test_mavlink_loop import render_descent20

    return render_descent20()


@pytest.fixture(scope="session")
def descent(descent20):
    """Every other frame of ``descent20``: the loop tests' N_FRAMES frames at FPS."""
    from test_mavlink_loop import every_other

    return every_other(descent20)
