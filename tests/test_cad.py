"""CAD comparison: ICP to a mesh, point-to-mesh distances, report.json, bad input."""
import json

import cv2
import numpy as np
import pytest
import trimesh
from scipy.optimize import brentq
from scipy.stats import norm

from pcstrain.cad.compare import compare, compare_many, error_statistics
from pcstrain.cad.meshes import CadMesh, load_mesh
from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Rig
from pcstrain.cad.registration import register
from pcstrain.errors import InputError
from pcstrain.stereo.triangulate import triangulate
from pcstrain.synth.rigs import look_at

from test_cli_calibrate import _assert_one_line_error, _run


def _bumpy(n=200):
    x, y = np.meshgrid(np.linspace(-50, 50, n), np.linspace(-40, 40, n))
    z = 3 * np.sin(x / 8) * np.cos(y / 6) + 2 * np.exp(-((x - 10) ** 2 + (y + 5) ** 2) / 100)
    V = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    F = np.vstack([np.column_stack([a, a + 1, a + n]), np.column_stack([a + 1, a + n + 1, a + n])])
    return V, F


@pytest.fixture(scope="module")
def mesh():
    V, F = _bumpy()
    return CadMesh(V, F)


def _sample(mesh, n, sigma, rng):
    idx = rng.integers(0, len(mesh.faces), n)
    bc = rng.dirichlet([1, 1, 1], n)
    P = np.einsum("nk,nkj->nj", bc, mesh.vertices[mesh.faces[idx]])
    return P + rng.normal(0, sigma, P.shape)


def _move(P, deg=3.0, shift=(2.0, 0.0, 0.0)):
    axis = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    R = cv2.Rodrigues(np.radians(deg) * axis)[0]
    t = np.array(shift)
    return (P - t) @ R, R, t  # cloud such that p_cad = R p + t


def test_recovers_3_degrees_and_2_mm(mesh):
    rng = np.random.default_rng(0)
    P = _sample(mesh, 20000, 0.05, rng)
    cloud, R, t = _move(P)
    result = compare(cloud, mesh)
    report, d, reg = result.report, result.distances, result.registration
    dR = reg.transform[:3, :3] @ R.T
    angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    assert angle < 0.004  # 0.0017 measured
    assert np.linalg.norm(reg.transform[:3, 3] - t) < 0.004  # 0.0018 mm measured
    # Isotropic noise sigma puts the normal distance ~N(0, sigma): p99 of |d| = 2.576 sigma (0.8 % off measured).
    assert report["p99_mm"] == pytest.approx(2.576 * 0.05, rel=0.02)
    assert report["rmse_mm"] == pytest.approx(0.05, rel=0.05)
    assert sum(report["histogram"]["counts"]) == report["n_points"] == 20000
    assert reg.converged and not reg.warnings


def test_robust_icp_ignores_outliers(mesh):
    rng = np.random.default_rng(1)
    P = _sample(mesh, 10000, 0.02, rng)
    P[:800] += rng.normal(0, 3.0, (800, 3))  # spatter 8 % of the cloud
    cloud, R, t = _move(P, 1.0, (0.5, 0.3, 0.0))
    init = np.eye(4)
    robust = register(cloud, mesh, init, robust=True)
    plain = register(cloud, mesh, init, robust=False)
    err = lambda reg: np.linalg.norm(reg.transform[:3, 3] - t)  # noqa: E731
    assert err(robust) < 0.005 and err(plain) > 2 * err(robust)
    assert robust.n_inliers < 9500


def test_noise_free_cloud_registers(mesh):
    # A cloud exactly on the mesh has residuals of rounding size: the robust scale must not
    # weight every point out (it used to refuse with "no point of the cloud fits the mesh").
    P = _sample(mesh, 5000, 0.0, np.random.default_rng(2))
    cloud, R, t = _move(P, 0.5, (0.2, 0.0, 0.0))
    reg = register(cloud, mesh, np.eye(4), robust=True)
    assert np.linalg.norm(reg.transform[:3, 3] - t) < 1e-4
    assert reg.n_inliers == len(P) and reg.converged and not reg.warnings


def test_signed_distance_against_trimesh(mesh):
    rng = np.random.default_rng(2)
    P = _sample(mesh, 2000, 0.5, rng)
    d = mesh.signed_distance(P)
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    _, dist, _ = trimesh.proximity.closest_point(tm, P)
    assert np.allclose(np.abs(d), dist, atol=2e-5)
    # Positive on the side of the faces' normals (+z here).
    above = P + [0, 0, 5.0]
    assert np.all(mesh.signed_distance(above) > 0)


def _stereo_pair(baseline, distance=400.0, f_px=2000.0):
    """Two cameras ``baseline`` apart, ``distance`` above the part, both aimed at its centre."""
    cams = []
    for side in (-0.5, 0.5):
        R, t = look_at((side * baseline, 0.0, distance), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
        cams.append(Camera(K=[[f_px, 0, 639.5], [0, f_px, 511.5], [0, 0, 1]], R=R, t=t, image_size=(1280, 1024)))
    return cams


def _predicted_p99(cams, X, normals, sigma_px):
    """p99 of |normal distance| from first-order propagation of pixel noise through triangulation."""
    h = 1e-4
    J = np.stack([np.concatenate([(c.project(X + h * e) - c.project(X - h * e)) / (2 * h) for c in cams], axis=1)
                  for e in np.eye(3)], axis=2)  # (N, 4, 3)
    cov = sigma_px ** 2 * np.linalg.inv(np.einsum("nki,nkj->nij", J, J))
    s = np.sqrt(np.einsum("ni,nij,nj->n", normals, cov, normals))
    return brentq(lambda q: np.mean(2 * norm.cdf(q / s) - 1) - 0.99, 0.0, 10 * s.max())


def test_two_clouds_side_by_side(mesh):
    """The same part seen through a 40 mm and a 300 mm baseline with the same 0.1 px matching noise:
    each cloud's p99 equals what triangulation geometry predicts, so the wide rig's is several times lower."""
    rng = np.random.default_rng(3)
    idx = rng.integers(0, len(mesh.faces), 5000)
    X = np.einsum("nk,nkj->nj", rng.dirichlet([1, 1, 1], len(idx)), mesh.vertices[mesh.faces[idx]])
    noise = rng.normal(0, 0.1, (2, len(X), 2))  # identical pixel noise for both rigs
    clouds, predicted = {}, {}
    for name, baseline in (("narrow", 40.0), ("wide", 300.0)):
        cams = _stereo_pair(baseline)
        P, _ = triangulate(Rig({"a": cams[0], "b": cams[1]}), [c.project(X) + n for c, n in zip(cams, noise)])
        clouds[name] = _move(P, 0.5, (0.2, 0, 0))[0]
        predicted[name] = _predicted_p99(cams, X, mesh.face_normals[idx], 0.1)
    rep = compare_many(clouds, mesh, init=np.eye(4))
    for name in clouds:
        assert rep[name]["p99_mm"] == pytest.approx(predicted[name], rel=0.05), (name, rep[name]["p99_mm"], predicted)
    assert predicted["narrow"] > 4 * predicted["wide"]


def test_error_statistics():
    d = np.array([-0.2, -0.1, 0.0, 0.1, 0.2, 1.0])
    s = error_statistics(d, bins=10)
    assert s["n_points"] == 6 and sum(s["histogram"]["counts"]) == 6
    assert s["within"]["0.25"] == pytest.approx(5 / 6) and s["max_mm"] == 1.0


def test_cad_compare_cli(tmp_path, capsys, mesh):
    rng = np.random.default_rng(4)
    cloud, R, t = _move(_sample(mesh, 8000, 0.05, rng))
    trimesh.Trimesh(mesh.vertices, mesh.faces).export(tmp_path / "part.stl")
    pts = np.vstack([cloud, [[np.nan, 0, 0]]])
    np.savetxt(tmp_path / "cloud.csv", pts, delimiter=",", header="X,Y,Z", comments="")
    out = tmp_path / "report.json"
    code, stdout, err = _run(["cad-compare", "--points", str(tmp_path / "cloud.csv"), "--mesh", str(tmp_path / "part.stl"),
                              "-o", str(out)], capsys)
    assert code == 0, err
    rep = json.loads(out.read_text())
    for key in ("transform", "rmse_mm", "p99_mm", "n_points", "n_inliers", "histogram"):
        assert key in rep
    T = np.array(rep["transform"])
    assert T.shape == (4, 4) and np.allclose(T[:3, 3], t, atol=0.01)
    assert rep["n_points"] == 8000 and sum(rep["histogram"]["counts"]) == 8000
    assert any("NaN" in w for w in rep["warnings"])
    assert (tmp_path / "report_distances.vtp").exists()
    # Metres against millimetres.
    np.savetxt(tmp_path / "m.csv", cloud / 1000, delimiter=",", header="X,Y,Z", comments="")
    code, _, err = _run(["cad-compare", "--points", str(tmp_path / "m.csv"), "--mesh", str(tmp_path / "part.stl"),
                         "-o", str(tmp_path / "r2.json")], capsys)
    _assert_one_line_error(code, err, "metres")
    assert not (tmp_path / "r2.json").exists()


def test_bad_meshes_and_transforms(tmp_path, capsys):
    (tmp_path / "empty.stl").write_text("solid empty\nendsolid empty\n")
    with pytest.raises(InputError, match="no triangles"):
        load_mesh(tmp_path / "empty.stl")
    (tmp_path / "junk.stl").write_bytes(b"\x00\x01garbage")
    with pytest.raises(InputError, match="junk.stl"):
        load_mesh(tmp_path / "junk.stl")
    (tmp_path / "T.txt").write_text("1 0 0\n0 1 0\n")
    np.savetxt(tmp_path / "c.csv", np.random.default_rng(0).normal(size=(50, 3)), delimiter=",", header="X,Y,Z",
               comments="")
    V, F = _bumpy(20)
    trimesh.Trimesh(V, F).export(tmp_path / "p.stl")
    code, _, err = _run(["cad-compare", "--points", str(tmp_path / "c.csv"), "--mesh", str(tmp_path / "p.stl"),
                         "-o", str(tmp_path / "r.json"), "--init", str(tmp_path / "T.txt")], capsys)
    _assert_one_line_error(code, err, "T.txt", "4x4")
    code, _, err = _run(["cad-compare", "--points", str(tmp_path / "nope.ply"), "--mesh", str(tmp_path / "p.stl"),
                         "-o", str(tmp_path / "r.json")], capsys)
    _assert_one_line_error(code, err, "nope.ply")
