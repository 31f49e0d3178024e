"""Shared fixtures: rendered ground-truth data (made once per session) and the public data path."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared(name: str) -> Path:
    """A folder of ../shared/data, or skip the test when it is absent."""
    path = SHARED_DATA / name
    if not path.is_dir():
        pytest.skip(f"public data set {name} not found at {path}")
    return path


@pytest.fixture(scope="session")
def stereo_board_views():
    """The reference stereo rig and 12 rendered chessboard views per camera (noise 0.5 grey)."""
    from pcstrain.camera.boards import parse_board
    from pcstrain.synth.rigs import board_views, stereo_board_rig

    rig = stereo_board_rig()
    spec = parse_board("chessboard:11:8:15")
    left, right = board_views(rig, spec, 12, seed=1)
    return rig, spec, left, right


@pytest.fixture(scope="session")
def cell_sheet_images():
    """The reference triaxial rig and each camera's rendered image of the wrapped sheet."""
    from pcstrain.camera.sheet import sheet_from_dict
    from pcstrain.synth.rigs import CELL_SHEET, sheet_images, triaxial_rig

    rig = triaxial_rig()
    spec = sheet_from_dict(CELL_SHEET)
    return rig, spec, sheet_images(rig, spec)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
