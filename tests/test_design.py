"""Rig design: depth resolution (Eq. 6 against triangulation), SLSQP layout, depth of field, speckle."""
import itertools

import numpy as np
import pytest
from scipy.optimize import brentq

from pcstrain.design.layout import (LayoutConstraints, _constraints, aperture_for_depth_of_field, depth_of_field,
                                    depth_resolution_eq6, depth_resolution_measured, optimise_layout)
from pcstrain.camera.rig import rig_cameras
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


@pytest.fixture(scope="module")
def optimised():
    c = LayoutConstraints()
    return c, optimise_layout(c, starts=6)


def test_optimised_layout_is_feasible_and_nothing_feasible_beats_it(optimised):
    c, layout = optimised
    assert layout.success and len(layout.table()) == 6
    best = np.array([layout.baseline_mm, layout.height_mm, np.radians(layout.pan_deg)])
    cons = _constraints(c)

    def feasible(v):
        return all(np.all(g["fun"](v) >= -1e-9) for g in cons)

    def resolution(v):
        return depth_resolution_measured(*v, c.f_px, c.sensor_px)

    assert feasible(best) and layout.distance_mm >= c.min_focus - 1e-6
    assert layout.depth_resolution_mm == pytest.approx(resolution(best))
    # Seen through the cameras themselves: both ends of the patch are in every image.
    ends = np.array([[-c.patch_length / 2, 0, 0], [c.patch_length / 2, 0, 0]])
    for cam in rig_cameras(*best, c.f_px, c.sensor_px):
        u = cam.project(ends)[:, 0]
        assert np.all((u > -0.5 - 1e-6) & (u < c.sensor_px[0] - 0.5 + 1e-6)), u
    # No feasible neighbour (0.2 % and 2 % steps along every combination of axes) is better ...
    steps = [best * (1 + s * np.array(d)) for d in itertools.product((-1, 0, 1), repeat=3) if any(d)
             for s in (0.002, 0.02)]
    assert all(resolution(v) >= layout.depth_resolution_mm for v in steps if feasible(v))
    # ... nor is any feasible layout of a coarse grid over the whole search space.
    grid = itertools.product(np.linspace(10, 900, 12), np.linspace(20, 450, 12), np.radians(np.linspace(0, 80, 12)))
    on_grid = [resolution(v) for v in grid if feasible(v)]
    assert len(on_grid) > 5 and min(on_grid) > layout.depth_resolution_mm
    assert layout.depth_resolution_mm < depth_resolution_measured(60.0, 200.0, np.radians(8), c.f_px)


def test_optimised_layout_sees_every_corner_of_the_patch(optimised):
    """Regression: the width constraint once took the distance to the patch centre as every corner's depth,
    and the near corners of a panned camera fell outside its image."""
    c, layout = optimised
    corners = np.array([[x, y, 0.0] for x in (-c.patch_length / 2, c.patch_length / 2)
                        for y in (-c.patch_width / 2, c.patch_width / 2)])
    for cam in rig_cameras(layout.baseline_mm, layout.height_mm, np.radians(layout.pan_deg), c.f_px, c.sensor_px):
        uv = cam.project(corners)
        assert np.all((uv > -0.5 - 1e-6) & (uv < np.array(c.sensor_px) - 0.5 + 1e-6)), uv


def _thin_lens_depth_of_field(N, f, c, s):
    """Far minus near limit where a thin lens focused at ``s`` blurs a point into a circle of diameter ``c``."""
    image = lambda d: f * d / (d - f)  # noqa: E731  (lens-to-image distance of an object at d)

    def blur(d):  # blur-circle diameter on the sensor, aperture f / N
        return (f / N) * abs(image(d) - image(s)) / image(d)

    near = brentq(lambda d: blur(d) - c, 1.0001 * f, s)
    far = brentq(lambda d: blur(d) - c, s, 1e9) if blur(1e9) > c else np.inf
    return far - near


@pytest.mark.parametrize("N, s, rel", [(8.0, 230.0, 0.08), (4.0, 2000.0, 0.01)])
def test_depth_of_field_matches_thin_lens_blur_circles(N, s, rel):
    # Eq. 7 is the thin-lens result with the object distance s in place of s - f: within f / s of it.
    dof = depth_of_field(N, 16.0, 0.005, s)
    assert dof == pytest.approx(_thin_lens_depth_of_field(N, 16.0, 0.005, s), rel=rel)
    assert aperture_for_depth_of_field(dof, 16.0, 0.005, s) == pytest.approx(N)
    # Beyond the hyperfocal distance the far limit is at infinity in both; just short of Eq. 7's, in neither.
    hyperfocal_N = 16.0 ** 2 / (0.005 * (s - 16.0))
    assert depth_of_field(1.01 * hyperfocal_N, 16.0, 0.005, s) == float("inf")
    assert _thin_lens_depth_of_field(1.01 * hyperfocal_N, 16.0, 0.005, s) == float("inf")
    N_short = 0.99 * 16.0 ** 2 / (0.005 * s)
    assert np.isfinite(depth_of_field(N_short, 16.0, 0.005, s))
    assert np.isfinite(_thin_lens_depth_of_field(N_short, 16.0, 0.005, s))


def test_speckle_design_rates_sizes():
    small = rate_speckle(design_speckle(40, 30, 0.2, 8.0), 40, 30, 8.0)
    good = rate_speckle(design_speckle(40, 30, 0.5, 8.0), 40, 30, 8.0)
    assert "too small" in small.report.verdict and good.report.verdict == "good pattern"
    for e, (mean, std) in good.strain_errors.items():
        assert abs(mean) < 1e-4 and std < 1e-3
    img = print_image(design_speckle(20, 10, 0.5, 8.0), 20, 10, dpi=300)
    assert img.shape == (118, 236) and img.min() < 50 and img.max() > 200
