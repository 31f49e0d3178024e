import numpy as np
import pytest

from pcstrain.camera.dlt import calibrate_from_targets, decompose_projection, dlt_projection
from pcstrain.camera.model import Camera
from pcstrain.errors import InputError
from pcstrain.synth.rigs import look_at


def _camera(dist=(0, 0, 0, 0, 0)):
    R, t = look_at([-300.0, 20.0, -400.0], [0.0, 0.0, 0.0], up=(0.0, -1.0, 0.0))
    return Camera(K=[[2500, 0, 640], [0, 2502, 512], [0, 0, 1]], dist=dist, R=R, t=t, image_size=(1280, 1024))


def _targets(cam, rng, n=100, depth=100.0):
    """n targets spread over the image at 500 +- depth mm from the camera."""
    uv = rng.uniform([40, 40], [1240, 980], (n, 2))
    origin, d = cam.rays(uv)
    return origin + d * (np.linalg.norm(cam.center) + rng.uniform(-depth, depth, (n, 1)))


def test_dlt_from_100_noisy_targets_meets_floors():
    """K within 0.1 % and the camera centre within 0.1 mm at 500 mm (median of 10 noise draws)."""
    k_err, c_err, rms = [], [], []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        cam = _camera()
        X = _targets(cam, rng)
        uv = cam.project(X) + rng.normal(0, 0.05, (len(X), 2))
        fit = calibrate_from_targets(X, uv, cam.image_size, dist_terms=(False,) * 5)
        nonzero = cam.K != 0
        k_err.append(np.max(np.abs(fit.camera.K[nonzero] / cam.K[nonzero] - 1)))
        c_err.append(np.linalg.norm(fit.camera.center - cam.center))
        rms.append(fit.rms_px)
    assert np.linalg.norm(_camera().center) == pytest.approx(500, rel=0.01)
    assert np.median(k_err) < 0.001 and np.max(k_err) < 0.002
    assert np.median(c_err) < 0.1 and np.max(c_err) < 0.2
    assert np.median(rms) == pytest.approx(0.05 * np.sqrt(2), rel=0.2)


def test_dlt_with_lens_distortion_refined():
    f_err, pp_err, c_err, k1 = [], [], [], []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        cam = _camera(dist=(-0.1, 0.2, 0, 0, 0))
        X = _targets(cam, rng)
        uv = cam.project(X) + rng.normal(0, 0.05, (len(X), 2))
        est = calibrate_from_targets(X, uv, cam.image_size, dist_terms=(True, True, False, False, False)).camera
        f_err.append(np.max(np.abs(np.diag(est.K)[:2] / np.diag(cam.K)[:2] - 1)))
        pp_err.append(np.linalg.norm(est.K[:2, 2] - cam.K[:2, 2]))
        c_err.append(np.linalg.norm(est.center - cam.center))
        k1.append(est.dist[0])
    assert np.median(f_err) < 0.001 and np.median(pp_err) < 1.0 and np.median(c_err) < 0.1
    assert np.max(c_err) < 0.2
    assert np.median(k1) == pytest.approx(-0.1, abs=0.01)


def test_rq_gives_positive_diagonal_and_proper_rotation(rng):
    cam = _camera()
    X = _targets(cam, rng, n=30)
    P = dlt_projection(X, cam.project(X))
    K, R, t = decompose_projection(P)
    assert np.all(np.diag(K) > 0) and K[2, 2] == pytest.approx(1)
    assert np.linalg.det(R) == pytest.approx(1) and np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.allclose(K, cam.K, rtol=1e-6, atol=1e-4)
    assert np.allclose(R, cam.R, atol=1e-8) and np.allclose(t, cam.t, atol=1e-5)
    # P is defined up to scale and sign: the decomposition must not care.
    K2, R2, t2 = decompose_projection(-3.0 * P)
    assert np.allclose(R2, R) and np.allclose(K2, K)


def test_coplanar_targets_are_refused(rng):
    cam = _camera()
    X = rng.uniform(-50, 50, (40, 3))
    X[:, 2] = 0.0
    with pytest.raises(InputError, match="coplanar"):
        dlt_projection(X, cam.project(X))


def test_too_few_targets_are_refused(rng):
    cam = _camera()
    X = _targets(cam, rng, n=5)
    with pytest.raises(InputError, match="need at least 6"):
        dlt_projection(X, cam.project(X))
