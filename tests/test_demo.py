"""The demo end to end: every stage runs, the strains match the rendered truth, the figures are pictures."""
import json

import cv2
import numpy as np
import pytest

from pcstrain.pipeline.demo import AXIAL_STEPS, NU_LEVEL, POISSON, run_demo, zone_figures
from pcstrain.render.maps import rendering_available
from pcstrain.points import PointSeries
from pcstrain.synth.scenes import CylinderSpecimen


def test_demo_figures_on_the_material_points_it_renders():
    """The demo's strain figures (zones, fitted gauge and radial, Table 1) on the positions of the
    material points it renders, with 0.3 um of noise (what its reconstruction shows): gauge within
    1e-5 at every frame and Table-1 nu within 0.5 %, the claims :func:`test_demo_pipeline` makes
    through the images."""
    spec = CylinderSpecimen()
    a, Z = np.meshgrid(np.linspace(-22.0, 22.0, 30), np.linspace(45.0, 115.0, 48))
    rng = np.random.default_rng(0)
    pos = np.stack([spec.deformed(axial=ea, radial=-POISSON * ea).position(a.ravel(), Z.ravel()) for ea in AXIAL_STEPS])
    pos += rng.normal(0.0, 3e-4, pos.shape)
    _, zones, _, _, figures = zone_figures(PointSeries.from_arrays(pos))
    assert figures["max_gauge_error"] < 1e-5 and figures["max_radial_error"] < 1e-5
    assert all(abs(r["nu"] - POISSON) <= 0.005 * POISSON for r in figures["table1"])
    H = next(r for r in figures["table1"] if r["zone"] == "H")
    assert abs(H["E_sec_mpa"] - 60.0) <= 0.02 * 60.0
    assert {r["zone"] for r in figures["table1"]} == set(zones) == {"H", "H/3"} and NU_LEVEL >= 1e-3


@pytest.mark.slow
def test_demo_pipeline(tmp_path):
    lines = []
    report = run_demo(tmp_path, say=lines.append)
    assert any("report.md" in line for line in lines)
    for name in ("calibration.json", "points.csv", "strain.csv", "series.h5", "points.pvd", "report.md", "report.json"):
        assert (tmp_path / name).is_file(), name
    assert report["max_axial_error"] < 2e-4 and report["max_radial_error"] < 5e-4
    last = [r for r in report["zones"] if r["frame"] == len(AXIAL_STEPS) - 1]
    for r in last:
        assert abs(r["nu"] - POISSON) < 0.03
    # Gauge strains over fixed material points equal the truth at every frame; Table 1's nu within 0.5 %.
    assert report["max_gauge_error"] < 1e-5
    assert all(abs(r["nu"] - POISSON) <= 0.005 * POISSON for r in report["table1"])
    assert (tmp_path / "zones.csv").is_file() and (tmp_path / "zones_table1.csv").is_file()
    for png in ("map_e_axial.png", "map_e_radial.png", "modulus.png"):
        img = cv2.imread(str(tmp_path / png))
        assert img is not None and img.shape[0] > 300 and img.shape[1] > 400
        assert img.std() > 20  # a real picture, not a blank canvas
        # The colour bar of a map holds many distinct colours.
        if png.startswith("map"):
            right = img[:, int(img.shape[1] * 0.75):]
            assert len(np.unique(right.reshape(-1, 3), axis=0)) > 50
    assert json.loads((tmp_path / "report.json").read_text())["zones"]
    assert (tmp_path / "strain.pvd").is_file() and (tmp_path / "strain_frames" / "frame_00003.vtp").is_file()
    if rendering_available():
        img = cv2.imread(str(tmp_path / "map3d_e_axial.png"))
        assert img is not None and img.std() > 20
    assert not list(tmp_path.glob("**/*.part*"))
    # Per-frame maps on one colour scale, their animation, the quality and calibration plots, one HTML page.
    from PIL import Image

    with Image.open(tmp_path / "e_axial.gif") as gif:
        assert gif.n_frames == len(AXIAL_STEPS) - 1
    for png in ("dic_quality.png", "calibration_reprojection.png", "maps/e_axial_01.png"):
        img = cv2.imread(str(tmp_path / png))
        assert img is not None and img.std() > 20, png
    page = (tmp_path / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 8 and "strain.csv" in page and "calibration.json" in page
