"""Bad input across the commands: each gives a short error naming the culprit and a non-zero
exit, never a traceback, and leaves nothing that looks like a finished result."""
import errno
import json
import os
import shutil

import cv2
import pandas as pd
import numpy as np
import pytest

from pcstrain.points import PointSeries
from pcstrain.io.points_files import write_points_csv
from test_cli_calibrate import _assert_one_line_error, _run
from test_cli_reconstruct import _args, tyre_files  # noqa: F401 - fixture
from test_stereo_tyre import tyre_rig  # noqa: F401 - fixture


def _copy_series(folder, tmp_path):
    """A private copy of the three-frame series, to damage."""
    dst = tmp_path / "series"
    shutil.copytree(folder, dst)
    return dst


@pytest.mark.parametrize("damage, needle", [
    ("truncate", "right_2.png"),
    ("zero", "empty file"),
    ("resize", "frame 0 of this camera is"),
    ("text", "right_2.png"),
])
def test_reconstruct_damaged_image_mid_series(tyre_files, tmp_path, capsys, damage, needle):  # noqa: F811
    folder = _copy_series(tyre_files[0], tmp_path)
    victim = folder / "right_2.png"
    data = victim.read_bytes()
    if damage == "truncate":
        victim.write_bytes(data[: len(data) // 3])
    elif damage == "zero":
        victim.write_bytes(b"")
    elif damage == "resize":
        cv2.imwrite(str(victim), np.zeros((500, 700), np.uint8))
    else:
        victim.write_text("not an image at all")
    out = tmp_path / "out"
    code, _, err = _run(_args(folder, out), capsys)
    _assert_one_line_error(code, err, needle)
    assert not (out / "points.csv").exists() and not (out / "series.h5").exists()


@pytest.mark.parametrize("edit, needle", [
    (lambda text: text[: len(text) // 2], "calibration.json"),
    (lambda text: text.replace('"K"', '"Kx"'), "K"),
    (lambda text: text.replace("1024", "1000", 1), "1000"),
    (lambda text: json.dumps({**json.loads(text), "cell": {"r_inner": 70}}), "cell"),
])
def test_reconstruct_bad_calibration(tyre_files, tmp_path, capsys, edit, needle):  # noqa: F811
    folder = _copy_series(tyre_files[0], tmp_path)
    cal = folder / "calibration.json"
    cal.write_text(edit(cal.read_text()))
    code, _, err = _run(_args(folder, tmp_path / "out"), capsys)
    _assert_one_line_error(code, err, needle)


@pytest.mark.parametrize("extra, needle", [
    (["--mode", "blobs"], ("'--mode'", "'blobs'", "Usage:")),  # a word outside the choices: a usage error
    (["--reference", "last"], ("'--reference'", "'last'", "Usage:")),
    (["--mode", "ptv", "--reference", "previous"], "--reference previous"),
    (["--mode", "ptv", "--step", "10"], "--step does not apply"),
    (["--subset", "8"], "odd"),
    (["--roi", "0,0,9999,10"], "--roi"),
])
def test_reconstruct_bad_options(tyre_files, tmp_path, capsys, extra, needle):  # noqa: F811
    out = tmp_path / "out"
    code, _, err = _run(_args(tyre_files[0], out) + extra, capsys)
    _assert_one_line_error(code, err, *([needle] if isinstance(needle, str) else needle))
    assert code == 2
    assert not (out / "points.csv").exists()


def test_reconstruct_ptv_on_speckle_is_refused(tyre_files, tmp_path, capsys):  # noqa: F811
    out = tmp_path / "out"
    code, _, err = _run(_args(tyre_files[0], out)[:-2] + ["--mode", "ptv"], capsys)  # a speckle has no target dots
    _assert_one_line_error(code, err, "PTV")
    assert not (out / "points.csv").exists()


def test_reconstruct_unwritable_output_and_full_disk(tyre_files, tmp_path, capsys, monkeypatch):  # noqa: F811
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    code, _, err = _run(_args(tyre_files[0], blocker / "out"), capsys)
    _assert_one_line_error(code, err, "a_file")
    # The disk fills while the outputs are written: one line, and no points.csv.
    real_replace = os.replace

    def full(src, dst):
        if str(dst).endswith("points.csv"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", full)
    out = tmp_path / "out"
    code, _, err = _run(_args(tyre_files[0], out), capsys)
    _assert_one_line_error(code, err, "points.csv", "No space left")
    assert not (out / "points.csv").exists() and not list(out.glob(".*part*"))


def _points(tmp_path, X):
    ref = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0], [5, 5, 0.0]])
    path = tmp_path / "points.csv"
    write_points_csv(PointSeries.from_arrays(np.stack([ref, X])), path)
    return path


@pytest.mark.parametrize("value, needle", [(np.inf, "inf"), (np.nan, "NaN")])
def test_strain_rejects_non_finite_valid_points(tmp_path, capsys, value, needle):
    ref = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0], [5, 5, 0.0]])
    path = _points(tmp_path, ref * 1.01)
    text = path.read_text().splitlines()
    cols = text[-1].split(",")
    cols[2] = str(value)  # X of the last point, still flagged valid
    text[-1] = ",".join(cols)
    path.write_text("\n".join(text) + "\n")
    code, _, err = _run(["strain", "--points", str(path), "--surface", "plane", "-o", str(tmp_path / "s.csv")], capsys)
    _assert_one_line_error(code, err, "points.csv")
    assert needle.lower() in err.lower() and not (tmp_path / "s.csv").exists()


def test_strain_and_report_unwritable_outputs(tmp_path, capsys):
    ref = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0], [5, 5, 0.0]])
    path = _points(tmp_path, ref * 1.01)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    code, _, err = _run(["strain", "--points", str(path), "--surface", "plane", "-o", str(blocker / "s.csv")], capsys)
    _assert_one_line_error(code, err, "a_file")
    code, _, err = _run(["demo", str(blocker / "demo")], capsys)
    _assert_one_line_error(code, err, "a_file")


def test_dic_wrong_bit_depth_and_missing_files(tmp_path, capsys):
    img = (np.random.default_rng(0).random((200, 200)) * 255).astype(np.float32)
    cv2.imwrite(str(tmp_path / "float.tiff"), img)
    cv2.imwrite(str(tmp_path / "ok.png"), img.astype(np.uint8))
    code, _, err = _run(["dic", str(tmp_path / "ok.png"), str(tmp_path / "float.tiff"), "-o", str(tmp_path / "o.csv"),
                         "--step", "40"], capsys)
    # A 32-bit float image is read as the grey levels it holds: the same picture matches with zero motion.
    assert code == 0, err
    df = pd.read_csv(tmp_path / "o.csv")
    assert df.valid.all() and np.allclose(df[["u", "v"]], 0, atol=0.01)
    code, _, err = _run(["dic", str(tmp_path / "ok.png"), str(tmp_path / "nope.png"), "-o", str(tmp_path / "o.csv")],
                        capsys)
    _assert_one_line_error(code, err, "nope.png")


def test_cad_compare_bad_clouds(tmp_path, capsys):
    import trimesh

    trimesh.creation.box(extents=(20, 30, 40)).export(tmp_path / "box.stl")
    (tmp_path / "cloud.csv").write_text("X,Y,Z\n1,2\n")
    base = ["cad-compare", "--mesh", str(tmp_path / "box.stl"), "-o", str(tmp_path / "r.json"), "--points"]
    code, _, err = _run(base + [str(tmp_path / "cloud.csv")], capsys)
    _assert_one_line_error(code, err, "cloud.csv")
    (tmp_path / "inf.csv").write_text("X,Y,Z\n" + "inf,inf,inf\n" * 10)
    code, _, err = _run(base + [str(tmp_path / "inf.csv")], capsys)
    _assert_one_line_error(code, err, "no finite points")
    code, _, err = _run(base + [str(tmp_path / "missing.ply")], capsys)
    _assert_one_line_error(code, err, "missing.ply")
    assert not (tmp_path / "r.json").exists()


def test_physical_sense_warnings(tyre_files, tmp_path, capsys, caplog):  # noqa: F811
    folder = _copy_series(tyre_files[0], tmp_path)
    # A textureless frame: most points lost, said so (a warning), and the lost points stay invalid.
    cv2.imwrite(str(folder / "left_2.png"), np.full((768, 1024), 128, np.uint8))
    cal = json.loads((folder / "calibration.json").read_text())
    cal["rms_px"] = 3.5
    (folder / "calibration.json").write_text(json.dumps(cal))
    code, _, err = _run(_args(folder, tmp_path / "out"), capsys)
    assert code == 0, err
    assert "calibration RMS 3.50 px is high" in caplog.text
    assert "frames 2: fewer than half" in caplog.text and "left_2.png" in caplog.text
    series = pd.read_csv(tmp_path / "out" / "points.csv")
    lost = series[(series.frame == 2) & (series.valid == 0)]
    assert len(lost) > 0 and lost[["X", "Y", "Z"]].isna().all().all()
    # A cell block far from where the cameras look: no ray gets in.
    cal["rms_px"] = 0.05
    cal["cell"] = {"axis_point": [0, 5000, 0], "axis_dir": [1, 0, 0], "r_inner": 70, "r_outer": 80,
                   "n_outside": 1.0, "n_wall": 1.49, "n_inside": 1.33}
    (folder / "calibration.json").write_text(json.dumps(cal))
    caplog.clear()
    code, _, err = _run(_args(folder, tmp_path / "out2"), capsys)
    assert "rays into the cell" in caplog.text
    _assert_one_line_error(code, err, "camera right", "cell block")


def test_small_strain_beyond_its_range_is_warned(tmp_path, capsys, caplog):
    ref = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0], [5, 5, 0.0]])
    path = _points(tmp_path, ref * [1.2, 1, 1])
    code, _, _ = _run(["strain", "--points", str(path), "--surface", "plane", "-o", str(tmp_path / "s.csv"),
                       "--measure", "small"], capsys)
    assert code == 0 and "small (linear) strain reaches 20.0 %" in caplog.text
    caplog.clear()
    code, _, _ = _run(["strain", "--points", str(path), "--surface", "plane", "-o", str(tmp_path / "s2.csv")], capsys)
    assert code == 0 and "small (linear)" not in caplog.text


def test_report_on_damaged_results(tmp_path, capsys):
    (tmp_path / "notes.json").write_text("{broken")
    (tmp_path / "table.csv").write_bytes(b"\xff\xfe\x00garbage")
    (tmp_path / "strain.csv").write_text('frame,id\n0,"unclosed\n')
    code, out, err = _run(["report", str(tmp_path)], capsys)
    assert code == 0, err
    page = (tmp_path / "report.html").read_text()
    assert page.count("unreadable") >= 2
    code, _, err = _run(["report", str(tmp_path / "notes.json")], capsys)
    _assert_one_line_error(code, err, "notes.json", "not a results folder")
