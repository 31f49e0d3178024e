"""Rig design: depth resolution (Eq. 6 against triangulation), SLSQP layout, depth of field, speckle."""
import numpy as np
import pytest

from pcstrain.design.layout import (LayoutConstraints, aperture_for_depth_of_field, depth_of_field,
                                    depth_resolution_eq6, depth_resolution_measured, optimise_layout, rig_cameras)
from pcstrain.design.speckle import design_speckle, print_image, rate_speckle


def test_triangulated_depth_resolution_matches_the_parallel_rig_exactly():
    # Parallel cameras: Z = f t / d, so one pixel of disparity moves Z by Z^2 / (f t - Z).
    for t in (20.0, 60.0, 120.0):
        measured = depth_resolution_measured(t, 400.0, 0.0, 1400.0)
        assert measured == pytest.approx(400.0 ** 2 / (1400.0 * t - 400.0), rel=1e-6)


def test_eq6_agrees_for_narrow_baselines_and_fails_for_wide_ones():
    # Where the baseline is small against the distance, Eq. 6 and triangulation agree ...
    assert depth_resolution_eq6(400, 20, 0.0, 1400) == pytest.approx(depth_resolution_measured(20, 400, 0.0, 1400), rel=0.03)
    # ... but for the tyre rig's wide baseline the printed formula goes negative.
    assert depth_resolution_eq6(230, 350, np.radians(59), 1400) < 0 < depth_resolution_measured(350, 230, np.radians(59), 1400)


def test_rig_cameras_look_at_the_patch():
    left, right = rig_cameras(300.0, 150.0, np.radians(45), 1400.0, (1280, 1024))
    for cam in (left, right):
        uv = cam.project(np.zeros((1, 3)))[0]
        assert np.allclose(uv, [639.5, 511.5], atol=1e-6)
    assert np.linalg.norm(left.center - right.center) == pytest.approx(300.0)


def test_optimised_layout_is_feasible_and_beats_a_narrow_rig():
    c = LayoutConstraints()
    layout = optimise_layout(c, starts=6)
    assert layout.success
    assert layout.distance_mm >= c.min_focus - 1e-6
    assert layout.depth_resolution_mm < depth_resolution_measured(60.0, 200.0, np.radians(8), c.f_px)
    assert len(layout.table()) == 6


def test_depth_of_field_round_trip():
    dof = depth_of_field(8.0, 16.0, 0.005, 230.0)
    assert dof == pytest.approx(2 * 8 * 0.005 * 16 ** 2 * 230 ** 2 / (16 ** 4 - (8 * 0.005 * 230) ** 2))
    assert aperture_for_depth_of_field(dof, 16.0, 0.005, 230.0) == pytest.approx(8.0)
    assert depth_of_field(1000.0, 16.0, 0.005, 230.0) == float("inf")


def test_speckle_design_rates_sizes():
    small = rate_speckle(design_speckle(40, 30, 0.2, 8.0), 40, 30, 8.0)
    good = rate_speckle(design_speckle(40, 30, 0.5, 8.0), 40, 30, 8.0)
    assert "too small" in small.report.verdict and good.report.verdict == "good pattern"
    for e, (mean, std) in good.strain_errors.items():
        assert abs(mean) < 1e-4 and std < 1e-3
    img = print_image(design_speckle(20, 10, 0.5, 8.0), 20, 10, dpi=300)
    assert img.shape == (118, 236) and img.min() < 50 and img.max() > 200
