"""The per-point triangulation kernel: residuals, Jacobians and the invalid flag."""
import numpy as np

from pcstrain.camera.rig import Cell, Rig
from pcstrain.optics.cell import project_through_cell
from pcstrain.stereo.triangulate import triangulate_pixels
from pcstrain.synth.rigs import layout_rig, triaxial_rig

CELL = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)


def _plane_rig_points(n: int = 400, seed: int = 0):
    rig, R0, t0 = layout_rig(150.0, 300.0, np.radians(14.0), 2400.0, (1280, 1024))
    rng = np.random.default_rng(seed)
    local = np.column_stack([rng.uniform(-100, 100, n), rng.uniform(-80, 80, n), np.zeros(n)])
    return rig, local @ R0.T + t0


def _cell_rig_points(n: int = 300, seed: int = 5):
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(30, 80, n))
    return Rig(triaxial_rig().cameras, cell=CELL), np.column_stack(
        [37.5 * np.cos(th), 37.5 * np.sin(th), rng.uniform(20, 140, n)])


def _residual(rig: Rig, X: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    back = np.stack([project_through_cell(c, rig.cell, X)[0] for c in rig.cameras.values()])
    return np.sqrt(np.mean(np.sum((back - pixels) ** 2, axis=2), axis=0))


def test_small_reprojection_residuals_are_the_projected_ones_to_a_micropixel():
    # At sub-millipixel matching error the residual is cancellation-free (|P^T w|, not w^T P P^T w,
    # which lost ~1.5e-5 px to the point's 300 mm along the ray).
    for rig, X in (_plane_rig_points(), _cell_rig_points()):
        pixels = np.stack([project_through_cell(c, rig.cell, X)[0] for c in rig.cameras.values()])
        pixels += np.random.default_rng(1).normal(0, 5e-4, pixels.shape)
        Xt, _, reproj, ok = triangulate_pixels(rig, pixels)
        assert ok.all()
        assert np.abs(reproj - _residual(rig, Xt, pixels)).max() < 1e-6


def test_exact_pixels_give_the_points_and_the_jacobian_is_the_finite_difference():
    for rig, X in (_plane_rig_points(60), _cell_rig_points(60)):
        pixels = np.stack([project_through_cell(c, rig.cell, X)[0] for c in rig.cameras.values()])
        Xt, gap, reproj, ok, J = triangulate_pixels(rig, pixels, jacobian=True)
        assert ok.all() and np.abs(Xt - X).max() < 1e-9 and gap.max() < 1e-9 and reproj.max() < 1e-6
        h = 1e-3
        for k in range(len(pixels)):
            for a in range(2):
                step = np.zeros_like(pixels)
                step[k, :, a] = h
                numeric = (triangulate_pixels(rig, pixels + step)[0] - triangulate_pixels(rig, pixels - step)[0]) / (2 * h)
                # J comes from the rays through the neighbouring pixels (1 px away): first order.
                assert np.abs(numeric - J[k, :, :, a]).max() < 1e-3 * np.abs(J).max()


def test_a_lost_pixel_a_missed_wall_or_parallel_rays_leave_the_point_invalid():
    rig, X = _cell_rig_points(6)
    pixels = np.stack([project_through_cell(c, rig.cell, X)[0] for c in rig.cameras.values()])
    pixels[0, 1] = np.nan  # lost in one camera
    pixels[1, 2] = (-5000.0, -5000.0)  # a ray that misses the cell
    plane, _ = _plane_rig_points(1)
    same = np.stack([np.full((1, 2), 640.0)] * 2)
    twin = Rig({n: plane.cameras[plane.names[0]] for n in ("a", "b")})  # one camera twice: parallel rays
    for r, px, bad in ((rig, pixels, [1, 2]), (twin, same, [0])):
        Xt, gap, reproj, ok, J = triangulate_pixels(r, px, jacobian=True)
        assert not ok[bad].any() and ok[np.setdiff1d(np.arange(len(ok)), bad)].all()
        for a in (Xt[bad], gap[bad], reproj[bad], J[:, bad]):
            assert np.isnan(a).all()
