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
    report = compare(_sphere_cap(rng), CadMesh(*sphere), np.eye(4)).report
    assert any("3 of 6 degrees of freedom unconstrained (3 rotations" in w for w in report["warnings"])


def test_a_shape_that_fixes_the_pose_gets_no_freedom_warning():
    from test_cad import _bumpy, _sample

    mesh = CadMesh(*_bumpy(80))
    report = compare(_sample(mesh, 3000, 0.02, np.random.default_rng(4)), mesh, np.eye(4)).report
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


# --- reconstruct: frame order, pairing, per-frame residuals, resume and the folder lock ----------------------------

SHIFTS = (0.0, 0.3, 0.6)  # mm, across the epipolar lines, so a frame paired with the wrong moment shows


@pytest.fixture(scope="module")
def series_scene(tmp_path_factory):
    """Three frames of a small tyre-paper layout, named so that text order differs from natural order."""
    from pcstrain.synth.render import Plane, render
    from pcstrain.synth.rigs import layout_rig
    from pcstrain.synth.speckle import Speckle

    rig, R0, t0 = layout_rig(350.0, np.sqrt(230.0 ** 2 - 175.0 ** 2), np.radians(59.0), 600.0, (344, 256))
    folder = tmp_path_factory.mktemp("series")
    speckle = Speckle.random(120, 100, radius=1.0, density=0.5, seed=5)
    plane_t = R0 @ np.array([-60.0, -50.0, 0.0]) + t0
    rng = np.random.default_rng(0)
    for shift, lname, rname in zip(SHIFTS + (0.45,), ("L_1", "L_2", "L_10", None), ("R_01", "R_02", "R_10", "alt")):
        for cam, name in (("left", lname), ("right", rname)):
            if name is not None:
                img = render(rig.cameras[cam], Plane(R0, plane_t + R0 @ [0, shift, 0]), speckle.evaluate, rng=rng,
                             supersample=2)
                cv2.imwrite(str(folder / f"{name}.png"), img)
    save_rig(rig, folder / "calibration.json")
    return folder, R0


def _reconstruct(folder, out, left="L_*.png", right="R_*.png", calibration="calibration.json", roi=None):
    return ["reconstruct", "--calibration", str(folder / calibration), "--left", str(folder / left), "--right",
            str(folder / right), "-o", str(out), "--step", "16", "--subset", "21"] + (["--roi", roi] if roi else [])


def _shifts(out):
    from pcstrain.io.points_files import read_points_csv

    s = read_points_csv(out / "points.csv")
    d = s.positions - s.positions[0]
    return np.array([np.nanmedian(np.linalg.norm(d[k], axis=1)) for k in range(s.n_frames)]), s


@pytest.fixture(scope="module")
def first_run(series_scene, tmp_path_factory):
    """L_1, L_2, L_10 against R_01, R_02, R_10: paired by natural order, every frame right."""
    import logging

    from pcstrain.cli import main

    folder, _ = series_scene
    out = tmp_path_factory.mktemp("run") / "out"
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    logging.getLogger("pcstrain").addHandler(handler)
    try:
        main(_reconstruct(folder, out))  # returns on success, exits otherwise
    finally:
        logging.getLogger("pcstrain").removeHandler(handler)
    return out, "\n".join(r.getMessage() for r in records)


def test_frames_follow_natural_order(first_run):
    out, stderr = first_run
    shifts, series = _shifts(out)
    assert series.valid[0].sum() > 50
    assert np.allclose(shifts, SHIFTS, atol=0.005), shifts
    assert "redoing" not in stderr and "residual" not in stderr and "disagree" not in stderr


def _copy_run(first_run, tmp_path):
    import shutil

    shutil.copytree(first_run[0], tmp_path / "out")
    return tmp_path / "out"


def test_resume_redoes_every_frame_when_the_roi_changes(series_scene, first_run, tmp_path, capsys, caplog):
    folder, _ = series_scene
    out = _copy_run(first_run, tmp_path)
    code, _, err = _run(_reconstruct(folder, out, roi="0,0,343,180"), capsys)
    assert code == 0, err
    assert "redoing saved frames 1, 2: roi changed" in caplog.text and "resuming" not in caplog.text
    assert np.allclose(_shifts(out)[0], SHIFTS, atol=0.005)


def test_resume_redoes_every_frame_when_the_calibration_changes(series_scene, first_run, tmp_path, capsys, caplog):
    folder, _ = series_scene
    cal = json.loads((folder / "calibration.json").read_text())
    cal["cameras"]["right"]["dist"][0] += 1e-3
    (tmp_path / "cal.json").write_text(json.dumps(cal))
    out = _copy_run(first_run, tmp_path)
    code, _, err = _run(_reconstruct(folder, out, calibration=tmp_path / "cal.json"), capsys)
    assert code == 0, err
    assert "redoing saved frames 1, 2: calibration changed" in caplog.text


def test_resume_redoes_only_the_frame_whose_image_was_replaced(series_scene, first_run, tmp_path, capsys, caplog):
    import shutil

    folder, _ = series_scene
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for f in folder.glob("*.png"):
        shutil.copy(f, imgs)
    shutil.copy(folder / "calibration.json", imgs)
    shutil.copy(folder / "alt.png", imgs / "R_10.png")  # frame 2's right view now of another moment
    (imgs / "L_10.png").write_bytes((folder / "L_10.png").read_bytes())
    out = _copy_run(first_run, tmp_path)
    code, _, err = _run(_reconstruct(imgs, out), capsys)
    assert code == 0, err
    assert "redoing saved frame 2: images changed" in caplog.text
    # The mispaired frame is computed from its new images and named: its rays no longer meet.
    assert "frame 2 (L_10.png, R_10.png): median reprojection residual" in caplog.text


def test_a_second_run_into_the_same_folder_is_refused(series_scene, tmp_path, capsys):
    import subprocess
    import sys

    folder, _ = series_scene
    out = tmp_path / "busy"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, os, sys, time\n"
                               f"fd = os.open({str(out / '.pcstrain.lock')!r}, os.O_RDWR | os.O_CREAT)\n"
                               "fcntl.flock(fd, fcntl.LOCK_EX)\nos.write(fd, b'pid %d on host h' % os.getpid())\n"
                               "print('held', flush=True)\ntime.sleep(60)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        code, _, err = _run(_reconstruct(folder, out), capsys)
        _assert_one_line_error(code, err, str(out), "another pcstrain run", f"pid {holder.pid}")
        assert not (out / "points.csv").exists() and not (out / "frames").exists()
    finally:
        holder.kill()
        holder.wait()


def test_a_lock_left_by_a_dead_run_is_taken_over(series_scene, first_run, tmp_path, capsys):
    folder, _ = series_scene
    out = _copy_run(first_run, tmp_path)
    (out / ".pcstrain.lock").write_text("pid 999999 on host h, since 2026-01-01 00:00:00\n")
    code, _, err = _run(_reconstruct(folder, out), capsys)
    assert code == 0, err
    assert not (out / ".pcstrain.lock").exists()


def test_pairing_by_natural_order_warns_when_the_numbers_disagree(tmp_path, caplog):
    from pcstrain.io.images import expand_glob, pair_frames

    for name in ("L_0", "L_1", "L_2", "L_3", "R_1", "R_2", "R_3", "R_5", "S_01", "S_02", "S_03", "S_04"):
        (tmp_path / f"{name}.png").write_bytes(b"")
    left = expand_glob(str(tmp_path / "L_*.png"))
    frames = pair_frames({"left": left, "right": expand_glob(str(tmp_path / "R_*.png"))})
    assert [f[1].name for f in frames] == ["R_1.png", "R_2.png", "R_3.png", "R_5.png"]
    assert "frame 3 pairs" in caplog.text and "R_5.png" in caplog.text
    caplog.clear()
    pair_frames({"left": left, "right": expand_glob(str(tmp_path / "S_*.png"))})  # counting from 1: no warning
    assert caplog.text == ""
    with pytest.raises(InputError, match="different frame counts: left 4, right 3"):
        pair_frames({"left": left, "right": left[:3]})


# --- surface models judged against the points' own noise ------------------------------------------------------------

def _points_csv(path, ref, stretch=0.002, sigma=0.01, seed=0):
    from pcstrain.points import PointSeries
    from pcstrain.io.points_files import write_points_csv

    rng = np.random.default_rng(seed)
    cur = ref * [1 + stretch, 1 + stretch, 1 - stretch]
    noisy = np.stack([ref, cur]) + rng.normal(0, sigma, (2,) + ref.shape)
    write_points_csv(PointSeries.from_arrays(noisy), path)
    return path


def _tube(arc_deg, r=37.5, h=60.0, step=2.0):
    th, z = np.meshgrid(np.radians(np.arange(-arc_deg / 2, arc_deg / 2, np.degrees(step / r))), np.arange(0, h, step))
    return np.column_stack([r * np.cos(th.ravel()), r * np.sin(th.ravel()), z.ravel()]) + [0, 0, 400.0]


@pytest.mark.parametrize("shape, surface, needle", [
    ("plate", "cylinder", "cylinder fit"),   # a flat plate has no cylinder axis or radius
    ("tube", "plane", "folds"),              # a whole tube cannot be mapped onto one plane
])
def test_strain_refuses_a_surface_model_that_does_not_fit(tmp_path, capsys, shape, surface, needle):
    g = np.mgrid[0:40:1.0, 0:30:1.0].reshape(2, -1).T
    ref = np.column_stack([g, np.full(len(g), 300.0)]) if shape == "plate" else _tube(360)
    src = _points_csv(tmp_path / "points.csv", ref)
    out = tmp_path / "strain.csv"
    code, _, err = _run(["strain", "--points", str(src), "--surface", surface, "-o", str(out)], capsys)
    _assert_one_line_error(code, err, needle, "residual RMS", "noise")
    assert not out.exists()


def test_a_noisy_cylinder_passes_and_its_noise_is_measured(tmp_path, capsys):
    from pcstrain.mesh.surfaces import local_geometry

    ref = _tube(120)
    assert local_geometry(ref + np.random.default_rng(1).normal(0, 0.01, ref.shape))[0] == pytest.approx(0.01, rel=0.2)
    src = _points_csv(tmp_path / "points.csv", ref)
    code, _, err = _run(["strain", "--points", str(src), "--surface", "cylinder", "-o", str(tmp_path / "s.csv")], capsys)
    assert code == 0 and "warning" not in err, err


# --- calibrate stereo: lists that do not pair the same board poses ---------------------------------------------------

@pytest.mark.slow
def test_calibrate_stereo_refuses_mispaired_views(stereo_board_views, tmp_path, capsys):
    _, _, left, right = stereo_board_views
    n = 6
    for k in range(n):  # every right view is of the next pose: each camera alone calibrates fine
        cv2.imwrite(str(tmp_path / f"left_{k}.png"), left[k])
        cv2.imwrite(str(tmp_path / f"right_{k}.png"), right[(k + 1) % n])
    out = tmp_path / "calibration.json"
    code, _, err = _run(["calibrate", "stereo", "--board", "chessboard:11:8:15", "--left", str(tmp_path / "left_*.png"),
                         "--right", str(tmp_path / "right_*.png"), "-o", str(out)], capsys)
    _assert_one_line_error(code, err, "do not belong together")
    assert not out.exists()
