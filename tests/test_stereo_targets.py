"""Target-dot membranes through the cell: PTV and PTV-guided DIC, matched between cameras by label.

A dotted specimen (4 mm pitch, 1.5 mm dots) is ray-traced through the water-filled cell
into both cameras, then strained axially, barrelled and shifted; every dot's true
position is known from its material coordinates.
"""
import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from pcstrain.camera.rig import Cell, Rig
from pcstrain.cli import main
from pcstrain.io.calibration import save_rig
from pcstrain.io.points_files import read_series
from pcstrain.pipeline.run import reconstruct_series
from pcstrain.synth.rigs import triaxial_rig
from pcstrain.synth.scenes import CylinderSpecimen, render_specimen, specimen_dots

pytestmark = pytest.mark.slow  # minutes of rendering: `make test-all` runs it, `make test` (CI) does not

CELL = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)


@pytest.fixture(scope="module")
def dotted(tmp_path_factory):
    rig = Rig(triaxial_rig().cameras, cell=CELL)
    specimen = CylinderSpecimen()
    dots = specimen_dots(specimen)
    states = [specimen, specimen.deformed(axial=-0.005, barrel=0.003, shift=(0.1, 0.0, 0.0))]
    rng = np.random.default_rng(0)
    folder = tmp_path_factory.mktemp("dots")
    frames = []
    for k, state in enumerate(states):
        paths = []
        for name, cam in rig.cameras.items():
            p = folder / f"{name}_{k}.png"
            cv2.imwrite(str(p), render_specimen(cam, state, dots, CELL, rng=rng))
            paths.append(p)
        frames.append(paths)
    runs = {"hybrid": reconstruct_series(rig, frames, folder / "hybrid", mode="hybrid")}
    # Plain PTV through the command line, as a lab would run it.
    save_rig(rig, folder / "calibration.json")
    main(["reconstruct", "--calibration", str(folder / "calibration.json"), "--left", str(folder / "left_*.png"),
          "--right", str(folder / "right_*.png"), "-o", str(folder / "ptv"), "--mode", "ptv"])
    runs["ptv"] = read_series(folder / "ptv" / "points.csv")
    return specimen, dots, states, runs


def _errors(specimen, dots, states, series):
    """Per-dot position error in each frame and displacement error, with each dot's azimuth."""
    X0 = series.positions[0]
    a = specimen.radius * np.arctan2(X0[:, 1], X0[:, 0])
    _, j = cKDTree(dots.centres).query(np.column_stack([a, X0[:, 2]]))
    A, Z = dots.centres[j].T
    truth = [s.position(A, Z) for s in states]
    ok = series.valid[1]
    pos0 = np.linalg.norm(X0 - truth[0], axis=1)
    disp = np.linalg.norm((series.positions[1] - X0) - (truth[1] - truth[0]), axis=1)
    theta = np.degrees(np.arctan2(X0[:, 1], X0[:, 0]))
    return pos0, disp, ok, theta


def _rms(e):
    return float(np.sqrt(np.mean(e ** 2)))


def test_dots_are_matched_by_label_and_located(dotted):
    specimen, dots, states, runs = dotted
    for series in runs.values():
        pos0, disp, ok, theta = _errors(specimen, dots, states, series)
        assert series.n_points > 400 and ok.mean() > 0.9
        band = (theta > 20) & (theta < 90)  # seen by both cameras at moderate obliquity
        assert _rms(pos0[band]) < 0.01
        # A wrong label pairing would put points a pitch (4 mm) off: none is.
        assert np.nanmax(pos0) < 0.5


def test_hybrid_tracks_barrelling_to_microns_and_beats_plain_ptv(dotted):
    specimen, dots, states, runs = dotted
    rms = {}
    for mode, series in runs.items():
        _, disp, ok, theta = _errors(specimen, dots, states, series)
        band = ok & (theta > 20) & (theta < 90)
        rms[mode] = _rms(disp[band])
    # The triaxial paper's precision is 0.001-0.002 mm; displacements here reach 0.2 mm.
    assert rms["hybrid"] < 0.002
    assert rms["ptv"] < 0.006
    assert rms["hybrid"] < 0.6 * rms["ptv"]
