"""pcstrain reconstruct on files: outputs, resume after an interruption, and bad input."""
import json

import cv2
import numpy as np
import pandas as pd
import pytest

from pcstrain.io.calibration import save_rig
from pcstrain.io.points_files import read_series

from test_cli_calibrate import _assert_one_line_error, _run
from test_stereo_tyre import tyre_rig  # noqa: F401 - fixture
from pcstrain.synth.render import Plane, render
from pcstrain.synth.speckle import Speckle


@pytest.fixture(scope="module")
def tyre_files(tmp_path_factory, tyre_rig):  # noqa: F811
    rig, R0, t0 = tyre_rig
    folder = tmp_path_factory.mktemp("tyre")
    speckle = Speckle.random(120, 100, radius=0.35, density=0.5, seed=5)
    plane_t = R0 @ np.array([-60.0, -50.0, 0.0]) + t0
    rng = np.random.default_rng(0)
    for k, shift in enumerate((0.0, 0.1, 0.2)):
        for name, cam in rig.cameras.items():
            img = render(cam, Plane(R0, plane_t + R0 @ [shift, 0, 0]), speckle.evaluate, rng=rng, supersample=2)
            cv2.imwrite(str(folder / f"{name}_{k}.png"), img)
    save_rig(rig, folder / "calibration.json")
    return folder, R0


def _args(folder, out):
    return ["reconstruct", "--calibration", str(folder / "calibration.json"), "--left", str(folder / "left_*.png"),
            "--right", str(folder / "right_*.png"), "-o", str(out), "--step", "24"]


def test_reconstruct_outputs_and_resume(tyre_files, tmp_path, capsys, caplog):
    folder, R0 = tyre_files
    out = tmp_path / "run"
    code, stdout, err = _run(_args(folder, out), capsys)
    assert code == 0, err
    df = pd.read_csv(out / "points.csv")
    assert list(df.columns) == ["frame", "id", "X", "Y", "Z", "zncc", "valid"]
    series = read_series(out / "series.h5")
    assert series.n_frames == 3 and (out / "points.pvd").is_file() and (out / "frames" / "frame_00002.ply").is_file()
    settings = json.loads((out / "settings.json").read_text())
    assert settings["mode"] == "dic" and settings["dic"]["step"] == 24 and settings["frames"] == 3
    ok = series.valid[0] & series.valid[2]
    d = series.positions[2, ok] - series.positions[0, ok]
    assert np.allclose(d, R0 @ [0.2, 0, 0], atol=0.005)
    _assert_uncertainties(out, series)
    _assert_strain_sigmas(out, capsys)
    first = (out / "points.csv").read_bytes()
    # Interrupted after frame 1: frame 2's file is gone; a rerun redoes only that and ends identical.
    (out / "frames" / "frame_00002.npz").unlink()
    (out / "points.csv").unlink()
    code, _, err = _run(_args(folder, out), capsys)
    assert code == 0 and "resuming: 1 of 2 frames already done" in caplog.text
    assert (out / "points.csv").read_bytes() == first


def _assert_uncertainties(out, series):
    """series.h5 and the VTP carry each valid point's covariances: finite, positive, NaN where invalid."""
    import h5py
    import pyvista as pv

    with h5py.File(out / "series.h5") as h5:
        cov, dcov, sigma = h5["covariance"][...], h5["displacement_covariance"][...], h5["pixel_sigma"][...]
    F, n = series.valid.shape
    assert cov.shape == dcov.shape == (F, n, 3, 3) and sigma.shape == (F, 2, n, 2)
    ok = series.valid
    var = np.diagonal(cov[ok], axis1=1, axis2=2)
    assert np.all(var > 0) and np.all(np.sqrt(var) < 0.05)  # mm: a match's sigma is a few thousandths of a px
    assert np.all(np.isnan(cov[~ok])) and np.all(dcov[0][ok[0]] == 0)
    assert np.all(sigma[0, 0][ok[0]] == 0) and np.all(sigma[1:, 0][ok[1:]] > 0)  # the reference grid is exact
    cloud = pv.read(out / "frames" / "frame_00001.vtp")
    assert cloud["sigma_mm"].shape == (int(ok[1].sum()), 3) and cloud["covariance_mm2"].shape[1] == 9
    assert np.allclose(cloud["sigma_mm"], np.sqrt(var[ok[0].sum():][:int(ok[1].sum())]))


def _assert_strain_sigmas(out, capsys):
    """pcstrain strain on series.h5 writes sigma_COLUMN (the CST propagation of the stored covariances); on
    points.csv, which has none, it writes no sigma columns; --maps draws every column of every later frame."""
    import h5py

    from pcstrain.analysis.strain import column_sigmas, surface_strain

    code, stdout, err = _run(["strain", "--points", str(out / "series.h5"), "--surface", "plane", "-o",
                              str(out / "strain.csv"), "--maps"], capsys)
    assert code == 0 and "with sigma columns" in stdout, err
    df = pd.read_csv(out / "strain.csv")
    assert list(df.columns[-3:]) == ["sigma_e_xx", "sigma_e_yy", "sigma_e_xy"]
    later = df[df.frame > 0]
    has = later.e_xx.notna()
    assert has.sum() > 50 and np.all(later.sigma_e_xx[has] > 0) and later.sigma_e_xx[~has].isna().all()
    assert 1e-6 < later.sigma_e_xx[has].median() < 1e-3  # thousandths of a px over 24 px spacings
    with h5py.File(out / "series.h5") as h5:
        dcov = h5["displacement_covariance"][...]
    expect = column_sigmas(surface_strain(read_series(out / "series.h5")), dcov)["e_yy"].ravel()
    assert np.allclose(df.sigma_e_yy, expect, rtol=1e-6, equal_nan=True)
    assert sorted(p.name for p in (out / "strain_maps").iterdir()) == [
        f"{c}_{k:02d}.png" for c in ("e_xx", "e_xy", "e_yy") for k in (1, 2)]
    code, stdout, err = _run(["strain", "--points", str(out / "points.csv"), "--surface", "plane", "-o",
                              str(out / "strain_csv.csv")], capsys)
    assert code == 0 and "sigma" not in stdout and not any(c.startswith("sigma") for c in
                                                           pd.read_csv(out / "strain_csv.csv").columns)


def test_reconstruct_bad_input(tyre_files, tmp_path, capsys):
    folder, _ = tyre_files
    out = tmp_path / "bad"
    args = _args(folder, out)
    args[args.index("--right") + 1] = str(folder / "right_[01].png")
    code, _, err = _run(args, capsys)
    _assert_one_line_error(code, err, "different frame counts")
    cal = json.loads((folder / "calibration.json").read_text())
    right = cal["cameras"]["right"]
    cal["cameras"]["third"] = {**right, "t": [v + 10.0 for v in right["t"]]}  # a camera of its own place
    (tmp_path / "three.json").write_text(json.dumps(cal))
    args = _args(folder, out)
    args[args.index("--calibration") + 1] = str(tmp_path / "three.json")
    code, _, err = _run(args, capsys)
    _assert_one_line_error(code, err, "camera third", "no images")
    cal = json.loads((folder / "calibration.json").read_text())
    cal["cell"] = {"r_inner": 80, "r_outer": 70, "n_wall": 1.49, "n_inside": 1.33}
    (tmp_path / "cell.json").write_text(json.dumps(cal))
    args = _args(folder, out)
    args[args.index("--calibration") + 1] = str(tmp_path / "cell.json")
    code, _, err = _run(args, capsys)
    _assert_one_line_error(code, err, "r_inner < r_outer")
    assert not (out / "points.csv").exists()


def test_two_workers_give_identical_results(tyre_files, tmp_path, capsys):
    folder, _ = tyre_files
    one, two = tmp_path / "one", tmp_path / "two"
    assert _run(_args(folder, one), capsys)[0] == 0
    assert _run(_args(folder, two) + ["--workers", "2"], capsys)[0] == 0
    assert (one / "points.csv").read_bytes() == (two / "points.csv").read_bytes()


@pytest.mark.parametrize("sig", ["SIGKILL", "SIGINT"])
def test_killed_run_resumes_to_identical_results(tyre_files, tmp_path, sig):
    """Kill a real `pcstrain reconstruct` once a frame is on disk; the rerun finishes identically."""
    import signal
    import subprocess
    import sys
    import time

    import shutil

    src, _ = tyre_files
    folder = tmp_path / "frames"
    folder.mkdir()
    shutil.copy(src / "calibration.json", folder)
    for k in range(8):  # a longer series, so the signal lands mid-run
        for cam in ("left", "right"):
            shutil.copy(src / f"{cam}_{k % 3}.png", folder / f"{cam}_{k:02d}.png")
    ref_out, out = tmp_path / "ref", tmp_path / "killed"
    cmd = [sys.executable, "-m", "pcstrain"] + _args(folder, ref_out)[:-2] + ["--step", "12"]
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    cmd_k = [sys.executable, "-m", "pcstrain"] + _args(folder, out)[:-2] + ["--step", "12"]
    # A job started in the background inherits SIGINT ignored; give the child the usual Ctrl-C.
    proc = subprocess.Popen(cmd_k, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "frames" / "frame_00001.npz").exists() and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(getattr(signal, sig))
    proc.wait(timeout=60)
    assert proc.returncode != 0, "the run finished before the signal arrived"
    if sig == "SIGINT":
        assert proc.returncode == 130 and b"interrupted" in proc.stderr.read()
    assert not (out / "points.csv").exists()  # nothing that looks complete
    assert not list(out.glob("**/*.part*")) or sig == "SIGKILL"  # SIGKILL may leave a temp file, never a final one
    assert subprocess.run(cmd_k, capture_output=True).returncode == 0
    assert (out / "points.csv").read_bytes() == (ref_out / "points.csv").read_bytes()


def test_reference_previous_resumes_to_identical_results(tyre_files, tmp_path, capsys, caplog):
    folder, _ = tyre_files
    out = tmp_path / "prev"
    args = _args(folder, out) + ["--reference", "previous"]
    assert _run(args, capsys)[0] == 0
    first = (out / "points.csv").read_bytes()
    # Interrupted after frame 1: each camera's track restarts from the pixels saved for frame 1.
    (out / "frames" / "frame_00002.npz").unlink()
    (out / "points.csv").unlink()
    assert _run(args, capsys)[0] == 0 and "resuming: 1 of 2 frames already done" in caplog.text
    assert (out / "points.csv").read_bytes() == first
