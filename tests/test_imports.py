"""Imports of other tools' calibrations agree with those tools' conventions."""
import cv2
import numpy as np
import pytest
import scipy.io

from pcstrain.errors import InputError
from pcstrain.io.imports import cardan_to_matrix, import_calibration
from pcstrain.camera.rig import Rig
from pcstrain.stereo.triangulate import triangulate
from pcstrain.synth.rigs import stereo_board_rig

from conftest import shared


def test_opencv_filestorage_round_trip(tmp_path):
    rig = stereo_board_rig()
    left, right = rig.cameras["left"], rig.cameras["right"]
    for ext in ("yml", "xml"):
        path = tmp_path / f"stereo.{ext}"
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        for key, val in (("M1", left.K), ("D1", left.dist[None]), ("M2", right.K), ("D2", right.dist[None]),
                         ("R", right.R), ("T", right.t[:, None])):
            fs.write(key, val)
        fs.write("imageSize", np.array(left.image_size, float))
        fs.release()
        got = import_calibration(path)
        X = np.random.default_rng(0).uniform([-50, -50, 350], [50, 50, 500], (50, 3))
        for name in ("left", "right"):
            # The point projects where cv2.projectPoints (the source tool) puts it.
            cam = rig.cameras[name]
            ref = cv2.projectPoints(X, cv2.Rodrigues(cam.R)[0], cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
            assert np.allclose(got.cameras[name].project(X), ref, atol=1e-9)
        assert got.cameras["left"].image_size == left.image_size


def test_opencv_file_missing_key(tmp_path):
    path = tmp_path / "intr.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("M1", np.eye(3))
    fs.release()
    with pytest.raises(InputError, match="missing key D1"):
        import_calibration(path)


def test_unknown_format(tmp_path):
    path = tmp_path / "cal.txt"
    path.write_text("hello")
    with pytest.raises(InputError, match="not a recognised calibration"):
        import_calibration(path)


def test_cardan_angles_compose_z_y_x():
    R = cardan_to_matrix(10, 20, 30)
    a, b, g = np.radians([10, 20, 30])
    expected = (cv2.Rodrigues(np.array([0, 0, g]))[0] @ cv2.Rodrigues(np.array([0, b, 0]))[0]
                @ cv2.Rodrigues(np.array([a, 0, 0]))[0])
    assert np.allclose(R, expected)


def _dice_rows(path):
    rows = [line for line in open(path) if not line.startswith("***")]
    return np.loadtxt(rows[1:], delimiter=",")


def _match(A, B, xy, guess, half=15, search=6):
    """Integer template match of A's subset at xy in B near guess, refined by a parabola."""
    x, y = np.round(xy).astype(int)
    tpl = A[y - half:y + half + 1, x - half:x + half + 1]
    gx, gy = np.round(guess).astype(int)
    win = B[gy - half - search:gy + half + search + 1, gx - half - search:gx + half + search + 1]
    r = cv2.matchTemplate(win, tpl, cv2.TM_CCOEFF_NORMED)
    _, best, _, (i, j) = cv2.minMaxLoc(r)
    if not 0 < i < r.shape[1] - 1 or not 0 < j < r.shape[0] - 1:
        return None, best
    dx = 0.5 * (r[j, i - 1] - r[j, i + 1]) / (r[j, i - 1] - 2 * r[j, i] + r[j, i + 1])
    dy = 0.5 * (r[j - 1, i] - r[j + 1, i]) / (r[j - 1, i] - 2 * r[j, i] + r[j + 1, i])
    return np.array([gx - search + i + dx + (xy[0] - x), gy - search + j + dy + (xy[1] - y)]), best


def test_dice_xml_with_relative_extrinsics_fits_the_rendered_images():
    folder = shared("dice_stereo_epipolar_distortion")
    rig = import_calibration(folder / "cal.xml")
    left, right = rig.cameras["left"], rig.cameras["right"]
    # Camera 1's extrinsics are given relative to camera 0 (15 mm in front of the world origin).
    assert np.allclose(left.center, [0, 0, -15])
    assert rig.baseline() == pytest.approx(np.hypot(4.6984631039, 1.7101007166), rel=1e-6)
    A = cv2.imread(str(folder / "images" / "left_dist.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    B = cv2.imread(str(folder / "images" / "right_dist.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    gold = _dice_rows(folder / "gold" / "DICe_solution_0.txt")
    uv_l, X = gold[::9, 1:3], gold[::9, 5:8]
    # Where the imported model says each left subset appears in the right image, the image agrees.
    pred = right.project(X)
    found = [(_match(A, B, a, b)) for a, b in zip(uv_l, pred)]
    pairs = [(a, m) for a, (m, score) in zip(uv_l, found) if m is not None and score > 0.9]
    assert len(pairs) > 60
    uv_a = np.array([p[0] for p in pairs])
    uv_b = np.array([p[1] for p in pairs])
    _, reproj = triangulate(Rig({"a": left, "b": right}), [uv_a, uv_b])
    assert np.median(reproj) < 0.1


def test_vic3d_project_file_agrees_with_dice_reading():
    folder = shared("dice_stereo_static_calB")
    rig = import_calibration(folder / "cal.xml")
    assert rig.names == ["cam0", "cam1"] and rig.reference.image_size == (1280, 800)
    nc = scipy.io.netcdf_file(str(folder / "gold" / "DICe_solution_list.e"), "r", mmap=False)
    names = [b"".join(r).strip(b"\x00").decode() for r in nc.variables["name_nod_var"][:]]
    field = lambda n: np.array(nc.variables[f"vals_nod_var{names.index(n) + 1}"][0])  # noqa: E731
    model = np.column_stack([field(f"MODEL_COORDINATES_{c}") for c in "XYZ"])
    uv_l = np.column_stack([field("SUBSET_COORDINATES_X"), field("SUBSET_COORDINATES_Y")])
    uv_r = np.column_stack([field("STEREO_COORDINATES_X"), field("STEREO_COORDINATES_Y")])
    nc.close()
    X, _ = triangulate(rig, [uv_l, uv_r])
    # DICe triangulates the same pixel pairs to the same place in VIC-3D's world frame.
    assert np.median(np.linalg.norm(X - model, axis=1)) < 0.15
    assert rig.baseline() == pytest.approx(131.87, abs=0.01)
