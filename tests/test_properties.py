"""Property-based tests (hypothesis): parsers never fail with anything but a clear InputError,
and the geometry kernels keep their invariants over random inputs."""
import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pcstrain.camera.boards import parse_board
from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Cell, Rig
from pcstrain.errors import InputError
from pcstrain.io.calibration import load_rig, rig_from_dict, rig_to_dict
from pcstrain.optics.cell import project_through_cell, refract
from pcstrain.points import PointSeries
from pcstrain.io.points_files import read_points_csv, write_points_csv
from pcstrain.stereo.triangulate import intersect_rays, triangulate_pixels
from pcstrain.synth.rigs import look_at

# Derandomised: the same examples on every run, so CI is reproducible.
FAST = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture])
json_values = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=5),
                           lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
                           max_leaves=20)


@FAST
@given(json_values)
def test_calibration_parser_accepts_or_says_why(data):
    try:
        rig_from_dict(data, "calibration.json")
    except InputError as exc:
        assert "calibration.json" in str(exc) and "\n" not in str(exc)


@FAST
@given(st.text(max_size=300))
def test_calibration_file_of_any_text(tmp_path, text):
    path = tmp_path / "c.json"
    path.write_text(text)
    try:
        load_rig(path)
    except InputError as exc:
        assert "c.json" in str(exc)


def _camera(f, cx, k1, az):
    R, t = look_at([400 * np.cos(az), 400 * np.sin(az), 0.0], [0.0, 0.0, 0.0])
    return Camera(K=[[f, 0, cx], [0, f, 380.0], [0, 0, 1]], dist=[k1, 0.0, 0.0, 0.0, 0.0], R=R, t=t, image_size=(1024, 768))


@FAST
@given(st.floats(500, 5000), st.floats(300, 700), st.floats(-0.2, 0.2), st.floats(-np.pi, np.pi))
def test_calibration_round_trip(f, cx, k1, az):
    rig = Rig({"a": _camera(f, cx, k1, az), "b": _camera(f * 1.1, cx, -k1, az + 0.5)}, rms_px=0.1,
              cell=Cell(r_inner=70.0, r_outer=80.0))
    back = rig_from_dict(json.loads(json.dumps(rig_to_dict(rig))))
    for name in rig.names:
        a, b = rig.cameras[name], back.cameras[name]
        assert np.array_equal(a.K, b.K) and np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t)
    assert back.cell == rig.cell


@FAST
@given(st.text(max_size=40))
def test_board_spec_parser(text):
    try:
        parse_board(text)
    except InputError as exc:
        assert "\n" not in str(exc)


@FAST
@given(st.text(alphabet="frameidXYZvlc,0123456789.-naif\n ", max_size=200))
def test_points_csv_of_any_text(tmp_path, text):
    path = tmp_path / "points.csv"
    path.write_text(text)
    try:
        series = read_points_csv(path)
    except InputError as exc:
        assert "points.csv" in str(exc)
    else:
        # Whatever was accepted has no valid point without finite coordinates.
        assert np.all(np.isfinite(series.positions[series.valid]))


@FAST
@given(arrays(np.float64, (3, 7, 3), elements=st.floats(-1e4, 1e4)), arrays(np.bool_, (3, 7)))
def test_points_csv_round_trip(tmp_path, positions, valid):
    valid[0] = True
    positions = np.where(valid[..., None], positions, np.nan)
    path = tmp_path / "points.csv"
    write_points_csv(PointSeries.from_arrays(positions, valid=valid), path)
    back = read_points_csv(path)
    assert np.array_equal(back.valid, valid)
    # points.csv keeps 6 decimals: 1 nm, a thousandth of the best stereo precision.
    assert np.abs(back.positions[valid] - positions[valid]).max(initial=0) <= 5.0001e-7


unit = arrays(np.float64, 3, elements=st.floats(-1, 1)).filter(lambda v: np.linalg.norm(v) > 0.1).map(
    lambda v: v / np.linalg.norm(v))


@FAST
@given(unit, unit, st.floats(1.0, 2.0), st.floats(1.0, 2.0))
def test_snell_law(d, n, n1, n2):
    if d @ n > -1e-3:
        d = d - 2 * (d @ n) * n  # travel into the surface
        if d @ n > -1e-3:
            return
    t, tir = refract(d[None], n[None], n1, n2)
    sin_i = np.linalg.norm(np.cross(d, n))
    if tir[0]:
        assert n1 * sin_i > n2 * (1 - 1e-9)
        return
    t = t[0]
    assert abs(np.linalg.norm(t) - 1) < 1e-12
    assert abs(n1 * sin_i - n2 * np.linalg.norm(np.cross(t, n))) < 1e-9  # Snell
    assert abs(np.dot(np.cross(d, n), t)) < 1e-9  # in the plane of incidence
    assert t @ n < 0  # carries on through the surface


@FAST
@given(arrays(np.float64, 3, elements=st.floats(-100, 100)), st.integers(2, 5), st.integers(0, 2 ** 31))
def test_rays_through_a_point_meet_there(X, k, seed):
    rng = np.random.default_rng(seed)
    origins = X + rng.uniform(100, 500, (k, 1)) * rng.normal(size=(k, 3))
    d = X - origins
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if np.linalg.matrix_rank(d, tol=1e-3) < 2:
        return
    P, gap = intersect_rays(origins[:, None], d[:, None])
    assert np.allclose(P[0], X, atol=1e-7 * (1 + np.abs(X).max())) and gap[0] < 1e-6


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.floats(0.2, 1.4), st.floats(20, 140), st.floats(20, 37.5))
def test_forward_projection_through_the_cell_inverts_the_ray_trace(theta, z, r):
    cell = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)
    rig = Rig({"a": _camera(2600, 640, 0.0, 0.3), "b": _camera(2600, 640, 0.0, 1.3)}, cell=cell)
    X = np.array([[r * np.cos(theta), r * np.sin(theta), z - 80.0]])
    pixels = np.stack([project_through_cell(c, cell, X)[0] for c in rig.cameras.values()])
    if not np.all(np.isfinite(pixels)):
        return
    P, _, reproj, ok = triangulate_pixels(rig, pixels)
    assert ok[0] and np.allclose(P[0], X[0], atol=1e-6) and reproj[0] < 1e-4


@settings(max_examples=30, deadline=None, derandomize=True)
@given(arrays(np.float64, (2, 2), elements=st.floats(-0.1, 0.1)), arrays(np.float64, 3, elements=st.floats(-np.pi, np.pi)),
       arrays(np.float64, 3, elements=st.floats(-50, 50)), st.integers(0, 2 ** 31))
def test_cst_strain_of_any_uniform_deformation_and_rigid_motion(G, angles, shift, seed):
    import cv2

    from pcstrain.analysis.strain import surface_strain

    F = np.eye(2) + G
    if np.linalg.det(F) < 0.5:
        return
    rng = np.random.default_rng(seed)
    xy = (np.mgrid[0:7, 0:6].reshape(2, -1).T * 8.0 + rng.uniform(-2, 2, (42, 2)))  # a jittered grid
    ref = np.column_stack([xy, np.full(42, -100.0)])  # below the origin: the plane normal is +Z, y stays +Y
    Q = cv2.Rodrigues(angles)[0]
    cur = np.column_stack([xy @ F.T, np.full(42, -100.0)]) @ Q.T + shift
    field = surface_strain(PointSeries.from_arrays(np.stack([ref, cur])), "plane")
    w, V = np.linalg.eigh(F.T @ F)
    U = V @ np.diag(np.sqrt(w)) @ V.T  # the right stretch tensor: strain is U - I, rotation-free
    got = np.column_stack([field[c][1] for c in ("e_xx", "e_yy", "e_xy")])
    ok = np.all(np.isfinite(got), axis=1)
    assert ok.mean() > 0.9
    assert np.allclose(got[ok], [U[0, 0] - 1, U[1, 1] - 1, U[0, 1]], atol=1e-9)
