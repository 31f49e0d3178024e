"""Hostile input that used to give a wrong answer with exit 0: each case is now right or refused."""
import json

import cv2
import numpy as np
import pytest
import trimesh

from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Rig
from pcstrain.cad.compare import compare
from pcstrain.cad.meshes import CadMesh
from pcstrain.errors import InputError
from pcstrain.io.calibration import save_rig
from pcstrain.synth.rigs import stereo_board_rig

from test_cli_calibrate import _assert_one_line_error, _run


# --- degenerate calibrations: refused on import and never written --------------------------------------------------

def _opencv_file(path, **change):
    rig = stereo_board_rig()
    left, right = rig.cameras["left"], rig.cameras["right"]
    values = {"M1": left.K, "D1": left.dist[None], "M2": right.K, "D2": right.dist[None], "R": right.R,
              "T": right.t[:, None], "imageSize": np.array(left.image_size, float)}
    values.update(change)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, val in values.items():
        fs.write(key, np.asarray(val, float))
    fs.release()
    return path


@pytest.mark.parametrize("change, needle", [
    ({"M1": [[np.nan, 0, 320], [0, 1000, 240], [0, 0, 1]]}, "NaN"),
    ({"R": 2 * np.eye(3)}, "not a proper rotation"),
    ({"T": np.zeros((3, 1))}, "same place"),
    ({"imageSize": [0.0, 0.0]}, "image_size"),
])
def test_calibrate_import_refuses_degenerate_calibrations(tmp_path, capsys, change, needle):
    src = _opencv_file(tmp_path / "stereo.yml", **change)
    out = tmp_path / "calibration.json"
    code, _, err = _run(["calibrate", "import", str(src), "-o", str(out)], capsys)
    _assert_one_line_error(code, err, "stereo.yml", needle)
    assert not out.exists()


def test_what_pcstrain_writes_it_can_read(tmp_path):
    """The writer applies the reader's rules: a rig with both cameras in one place is never written."""
    cam = Camera(K=[[1000, 0, 320], [0, 1000, 240], [0, 0, 1]], image_size=(640, 480))
    out = tmp_path / "calibration.json"
    with pytest.raises(InputError, match="not written.*same place"):
        save_rig(Rig({"left": cam, "right": Camera(K=cam.K, image_size=(640, 480))}), out)
    bad = Camera(K=cam.K, R=2 * np.eye(3), t=[-100, 0, 0], image_size=(640, 480))
    with pytest.raises(InputError, match="not written.*right.R is not a proper rotation"):
        save_rig(Rig({"left": cam, "right": bad}), out)
    assert not out.exists()


# --- cad-compare ------------------------------------------------------------------------------------------------------

def _sphere_cap(rng, n=3000, radius=40.0, half_angle_deg=45.0, sigma=0.02):
    th = np.arccos(rng.uniform(np.cos(np.radians(half_angle_deg)), 1, n))
    ph = rng.uniform(0, 2 * np.pi, n)
    P = radius * np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    return P + rng.normal(0, sigma, P.shape)


@pytest.fixture(scope="module")
def sphere():
    s = trimesh.creation.icosphere(subdivisions=4, radius=40.0)
    return np.asarray(s.vertices), np.asarray(s.faces)


def test_sphere_cap_warns_of_three_free_rotations(sphere):
    rng = np.random.default_rng(3)
    report, _, _ = compare(_sphere_cap(rng), CadMesh(*sphere), np.eye(4))
    assert any("3 of 6 degrees of freedom unconstrained (3 rotations" in w for w in report["warnings"])


def test_a_shape_that_fixes_the_pose_gets_no_freedom_warning():
    from test_cad import _bumpy, _sample

    mesh = CadMesh(*_bumpy(80))
    report, _, _ = compare(_sample(mesh, 3000, 0.02, np.random.default_rng(4)), mesh, np.eye(4))
    assert not any("unconstrained" in w for w in report["warnings"])


@pytest.fixture
def cad_files(tmp_path, sphere):
    V, F = sphere
    cloud = _sphere_cap(np.random.default_rng(5), n=800)
    np.savetxt(tmp_path / "cloud.csv", cloud, delimiter=",", header="X,Y,Z", comments="")
    trimesh.Trimesh(V, F).export(tmp_path / "sphere.stl")
    return tmp_path


def test_cad_compare_refuses_a_mesh_with_nan_vertices(cad_files, capsys):
    mesh = trimesh.load(cad_files / "sphere.stl", process=True)
    V = np.array(mesh.vertices)
    V[7] = np.nan
    trimesh.Trimesh(V, mesh.faces, process=False).export(cad_files / "nan.stl")
    out = cad_files / "report.json"
    code, _, err = _run(["cad-compare", "--points", str(cad_files / "cloud.csv"), "--mesh", str(cad_files / "nan.stl"),
                         "-o", str(out), "--init", str(_identity(cad_files))], capsys)
    _assert_one_line_error(code, err, "nan.stl", "NaN", "faces use them")
    assert not out.exists()


def _identity(folder):
    np.savetxt(folder / "I.txt", np.eye(4))
    return folder / "I.txt"


@pytest.mark.parametrize("matrix, needle", [
    (np.diag([2.0, 2.0, 2.0, 1.0]), "not a rotation"),
    (np.diag([1.0, 1.0, -1.0, 1.0]), "mirror"),
    (np.array([[1, 0.3, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]), "not a rotation"),
    (np.vstack([np.eye(4)[:3], [0.1, 0, 0, 1]]), "last row"),
    (np.full((4, 4), np.nan), "16 NaN or Inf entries"),
])
def test_cad_compare_refuses_a_non_rigid_init(cad_files, capsys, matrix, needle):
    np.savetxt(cad_files / "T.txt", matrix)
    out = cad_files / "report.json"
    code, _, err = _run(["cad-compare", "--points", str(cad_files / "cloud.csv"), "--mesh",
                         str(cad_files / "sphere.stl"), "-o", str(out), "--init", str(cad_files / "T.txt")], capsys)
    _assert_one_line_error(code, err, "T.txt", needle)
    assert not out.exists()
