"""Per-point uncertainty: predicted standard deviations against the scatter of repeated noise draws.

Each scene is rendered once without noise; every draw adds fresh Gaussian noise to both
images, so the spread over draws is the measurement's own noise. Predictions must lie
within 20 % of the measured scatter (RMS over points of each point's spread over 20 draws).
"""
import numpy as np
import pytest

from pcstrain.dic.engine import DICSettings, correlate
from pcstrain.synth.speckle import Speckle, render_speckle

DRAWS = 20
SIZE = 128
NOISE = 2.0


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a ** 2)))


@pytest.fixture(scope="module")
def speckle_pair():
    sp = Speckle.random(SIZE, SIZE, radius=1.5, density=0.5, seed=3)
    c = SIZE / 2
    ref = render_speckle(sp, SIZE, SIZE, noise=0.0).astype(float)
    cur = render_speckle(sp, SIZE, SIZE, lambda x, y: ((x - c) / 1.03 + c - 0.37, y + 0.21), noise=0.0).astype(float)
    return ref, cur


@pytest.mark.parametrize("order, prefilter", [(1, 0.0), (1, 0.8), pytest.param(2, 0.0, marks=pytest.mark.slow)])
def test_match_sigma_predicts_scatter(speckle_pair, order, prefilter):
    """Also through a Gaussian prefilter, whose correlated noise the prediction must account for
    (without that it predicted half the scatter)."""
    ref, cur = speckle_pair
    rng = np.random.default_rng(7)
    disp, sigma = [], []
    for _ in range(DRAWS):
        res = correlate(ref + rng.normal(0, NOISE, ref.shape), cur + rng.normal(0, NOISE, cur.shape),
                        DICSettings(subset=21, step=12, order=order, prefilter_sigma=prefilter))
        disp.append(np.column_stack([res.u, res.v]))
        sigma.append(res.sigma)
    disp, sigma = np.array(disp), np.array(sigma)
    ok = np.all(np.isfinite(disp), axis=(0, 2)) & np.all(np.isfinite(sigma), axis=(0, 2))
    assert ok.sum() >= 40
    measured = np.std(disp[:, ok], axis=0, ddof=1)  # (points, 2)
    predicted = np.sqrt(np.mean(sigma[:, ok] ** 2, axis=0))
    for axis in (0, 1):
        ratio = _rms(predicted[:, axis]) / _rms(measured[:, axis])
        assert 0.8 <= ratio <= 1.2, (axis, ratio)


def test_point_covariance_through_the_cell_wall():
    """Pixel errors of known, different covariance per point and camera, refracted through a cell wall:
    the triangulated points' scatter over 20 draws is the propagated covariance's."""
    from pcstrain.camera.rig import Cell, Rig
    from pcstrain.optics.cell import project_through_cell
    from pcstrain.stereo.reconstruct import triangulate_pixels
    from pcstrain.stereo.uncertainty import propagate
    from pcstrain.synth.rigs import triaxial_rig

    rig = Rig(triaxial_rig().cameras, cell=Cell(r_inner=70.0, r_outer=80.0))
    rng = np.random.default_rng(3)
    a, z = np.radians(rng.uniform(40, 70, 150)), rng.uniform(60, 100, 150)
    X = np.column_stack([50 * np.cos(a), 50 * np.sin(a), z])
    pixels = np.stack([project_through_cell(cam, rig.cell, X)[0] for cam in rig.cameras.values()])
    # Anisotropic pixel covariances, 0.01 to 0.05 px, a different orientation at every point.
    s = rng.uniform(0.01, 0.05, (2, 150, 2))
    th = rng.uniform(0, np.pi, (2, 150))
    Rot = np.stack([np.stack([np.cos(th), -np.sin(th)], -1), np.stack([np.sin(th), np.cos(th)], -1)], -2)
    cov = Rot @ (s[..., :, None] ** 2 * np.eye(2)) @ np.swapaxes(Rot, -1, -2)
    L = np.linalg.cholesky(cov)
    tri = lambda px: triangulate_pixels(rig, px)[0]  # noqa: E731
    J = triangulate_pixels(rig, pixels, jacobian=True)[4]
    # The closed-form Jacobian is the triangulation's own derivative (central differences, 0.05 px).
    for c in range(2):
        for a_ in range(2):
            step = np.zeros_like(pixels)
            step[c, :, a_] = 0.05
            numeric = (tri((pixels + step)[:, :30]) - tri((pixels - step)[:, :30])) / 0.1
            assert np.max(np.abs(J[c, :30, :, a_] - numeric)) <= 0.01 * np.max(np.abs(numeric))
    predicted = propagate(J, cov)
    draws = np.array([tri(pixels + (L @ rng.normal(size=(2, 150, 2, 1)))[..., 0]) for _ in range(DRAWS)])
    measured = np.std(draws, axis=0, ddof=1)
    for k in range(3):
        ratio = _rms(np.sqrt(predicted[:, k, k])) / _rms(measured[:, k])
        assert 0.8 <= ratio <= 1.2, (k, ratio)


def test_strain_sigma_from_point_covariances():
    """A tilted plane's points with independent, anisotropic noise of a different covariance per point:
    the CST strains' scatter over 20 draws is the propagated sigma's."""
    from pcstrain.analysis.strain import strain_sigma_series, surface_strain
    from pcstrain.points import PointSeries

    rng = np.random.default_rng(4)
    gx, gy = np.meshgrid(np.arange(20) * 2.0, np.arange(15) * 2.0)
    tilt = np.radians(30)
    ref = np.column_stack([gx.ravel(), gy.ravel() * np.cos(tilt), 300 + gy.ravel() * np.sin(tilt)])
    n = len(ref)
    A = rng.normal(size=(n, 3, 3)) * rng.uniform(0.0005, 0.003, (n, 1, 1))
    A[:, 2] *= 3  # depth the worst, as in stereo
    cov = A @ np.swapaxes(A, 1, 2)
    L = np.linalg.cholesky(cov)
    cur = ref * [1.01, 1.0, 1.0]
    draws, sigma = [], []
    for _ in range(DRAWS):
        noisy = cur + (L @ rng.normal(size=(n, 3, 1)))[..., 0]
        field = surface_strain(PointSeries.from_arrays(np.stack([ref, noisy])), "plane")
        draws.append(field.values[1, :, :3])
        sigma.append(strain_sigma_series(field, np.stack([np.zeros_like(cov), cov]))[1])
    draws, sigma = np.array(draws), np.array(sigma)
    assert np.all(sigma[:, :, :] >= 0)
    measured = np.std(draws, axis=0, ddof=1)
    for k in range(3):
        ratio = _rms(np.sqrt(np.mean(sigma[..., k] ** 2, axis=0))) / _rms(measured[:, k])
        assert 0.8 <= ratio <= 1.2, (k, ratio)


@pytest.mark.slow  # 20 stereo reconstructions, ~2 min; the fast tests above prove each stage on its own
def test_stereo_sigmas_predict_scatter_end_to_end():
    """A converging rig (320 x 256 px) on a plane stretched 1 %: over 20 noise draws of both frames'
    images, predicted sigmas of frame 1's positions, displacements and CST strains against their
    scatter (measured 0.97-1.01, 0.99-1.01 and 0.97-1.01)."""
    from pcstrain.analysis.strain import strain_sigma_series, surface_strain
    from pcstrain.camera.model import Camera
    from pcstrain.camera.rig import Rig
    from pcstrain.points import PointSeries
    from pcstrain.stereo.reconstruct import StereoReconstructor
    from pcstrain.synth.render import Plane, render
    from pcstrain.synth.rigs import look_at

    W, H = 320, 256
    cams = {}
    for name, x in (("a", -90.0), ("b", 90.0)):
        R, t = look_at([x, -20.0, -400.0], [0.0, 0.0, 0.0], up=(0.0, -1.0, 0.0))
        cams[name] = Camera(K=[[1200, 0, (W - 1) / 2], [0, 1200, (H - 1) / 2], [0, 0, 1]], R=R, t=t, image_size=(W, H))
    rig = Rig(cams)
    speckle = Speckle.random(140, 110, radius=0.6, density=0.5, seed=8)  # ~1.8 px: well sampled
    plane = Plane(np.eye(3), np.array([-70.0, -55.0, 0.0]))

    def images(e):
        return [render(c, plane, lambda a, b: speckle.evaluate(a / (1 + e), b), noise=0.0, supersample=2).astype(float)
                for c in rig.cameras.values()]

    clean0, clean1 = images(0.0), images(0.01)
    rng = np.random.default_rng(0)
    P, C, D, DC, E, S = [], [], [], [], [], []
    for _ in range(DRAWS):
        recon = StereoReconstructor(rig, [i + rng.normal(0, NOISE, i.shape) for i in clean0],
                                    DICSettings(subset=21, step=12))
        f1, _ = recon.frame([i + rng.normal(0, NOISE, i.shape) for i in clean1])
        f0 = recon.frame0
        P.append(f1.points)
        C.append(f1.covariance)
        D.append(f1.points - f0.points)
        DC.append(f1.displacement_covariance)
        field = surface_strain(PointSeries.from_arrays(np.stack([f0.points, f1.points]),
                                                       valid=np.stack([f0.valid, f1.valid])), "plane")
        E.append(field.values[1, :, :3])
        S.append(strain_sigma_series(field, np.stack([f0.displacement_covariance, f1.displacement_covariance]))[1])
    P, C, D, DC, E, S = map(np.array, (P, C, D, DC, E, S))
    ok = np.all(np.isfinite(P), axis=(0, 2)) & np.all(np.isfinite(E), axis=(0, 2))
    assert ok.sum() > 300
    for values, cov in ((P, C), (D, DC)):
        for k in range(3):
            ratio = _rms(np.sqrt(np.mean(cov[:, ok, k, k], axis=0))) / _rms(np.std(values[:, ok, k], axis=0, ddof=1))
            assert 0.8 <= ratio <= 1.2, (k, ratio)
    for k in range(3):
        ratio = _rms(np.sqrt(np.mean(S[:, ok, k] ** 2, axis=0))) / _rms(np.std(E[:, ok, k], axis=0, ddof=1))
        assert 0.8 <= ratio <= 1.2, (k, ratio)
