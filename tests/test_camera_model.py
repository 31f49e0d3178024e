import cv2
import numpy as np
import pytest

from pcstrain.camera.model import Camera
from pcstrain.errors import InputError


def _camera(dist=(-0.25, 0.12, 0.001, -0.0008, 0.03), skew=0.0):
    R = cv2.Rodrigues(np.array([0.1, -0.25, 0.05]))[0]
    return Camera(K=[[1500, skew, 640], [0, 1502, 512], [0, 0, 1]], dist=dist, R=R, t=[10, -5, 400],
                  image_size=(1280, 1024))


def test_projection_matches_opencv(rng):
    cam = _camera()
    X = rng.uniform([-120, -100, -50], [120, 100, 50], (5000, 3))
    cv_uv = cv2.projectPoints(X, cv2.Rodrigues(cam.R)[0], cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
    assert np.max(np.abs(cam.project(X) - cv_uv)) < 1e-9


def test_skew_enters_as_s_times_y(rng):
    plain, skewed = _camera(skew=0.0), _camera(skew=0.7)
    X = rng.uniform([-50, -50, -20], [50, 50, 20], (100, 3))
    xd = plain.distort(plain.to_camera(X)[:, :2] / plain.to_camera(X)[:, 2:])
    assert np.allclose(skewed.project(X)[:, 0] - plain.project(X)[:, 0], 0.7 * xd[:, 1])


def test_back_projection_round_trip_below_1e6_px(rng):
    cam = _camera(skew=0.4)
    uv = rng.uniform([0, 0], [1279, 1023], (20000, 2))
    origin, d = cam.rays(uv)
    X = origin + d * rng.uniform(200, 800, (len(uv), 1))
    err = np.abs(cam.project(X) - uv)
    assert np.all(np.isfinite(err))
    assert err.max() < 1e-6


def test_undistortion_inverts_distortion_exactly(rng):
    cam = _camera()
    xn = rng.uniform(-0.4, 0.4, (10000, 2))
    assert np.max(np.abs(cam.undistort(cam.distort(xn)) - xn)) < 1e-12


def test_points_behind_camera_do_not_project():
    cam = Camera(K=np.diag([1000.0, 1000.0, 1.0]), image_size=(100, 100))
    uv = cam.project(np.array([[0.0, 0.0, -5.0], [0.0, 0.0, 5.0]]))
    assert np.all(np.isnan(uv[0])) and np.all(np.isfinite(uv[1]))


def test_centre_and_projection_matrix_agree():
    cam = _camera(dist=(0, 0, 0, 0, 0))
    Xh = np.array([1.0, 2.0, 3.0, 1.0])
    p = cam.P @ Xh
    assert np.allclose(p[:2] / p[2], cam.project(Xh[None, :3])[0])
    assert np.allclose(cam.to_camera(cam.center[None])[0], 0, atol=1e-9)


def test_too_many_distortion_terms_is_an_error():
    with pytest.raises(InputError, match="coefficients"):
        Camera(K=np.eye(3), dist=np.zeros(8))
