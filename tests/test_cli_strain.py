import numpy as np
import pandas as pd
import pytest

from pcstrain.points import PointSeries
from pcstrain.io.points_files import write_points_csv

from test_cli_calibrate import _assert_one_line_error, _run


def _points(tmp_path, lose=None):
    th, z = np.meshgrid(np.radians(np.arange(-60, 60.1, 4.0)), np.arange(0, 150.1, 5.0))
    ref = np.column_stack([37.5 * np.cos(th.ravel()), 37.5 * np.sin(th.ravel()), z.ravel()])
    pos = np.stack([ref, ref * [1.005, 1.005, 0.99]])
    valid = np.ones(pos.shape[:2], bool)
    if lose is not None:
        valid[1, lose] = False
    path = tmp_path / "points.csv"
    write_points_csv(PointSeries.from_arrays(pos, valid=valid), path)
    return path


def test_strain_cylinder_columns_and_values(tmp_path, capsys):
    path = _points(tmp_path, lose=[5])
    out = tmp_path / "strain.csv"
    code, stdout, _ = _run(["strain", "--points", str(path), "--surface", "cylinder", "-o", str(out)], capsys)
    assert code == 0 and "2 frames" in stdout
    df = pd.read_csv(out)
    assert list(df.columns) == ["frame", "id", "X", "Y", "Z", "e_axial", "e_circ", "e_radial"]
    last = df[df.frame == 1]
    assert np.allclose(last["e_axial"].dropna(), -0.01, atol=1e-6)
    assert np.allclose(last["e_radial"].dropna(), 0.005, atol=1e-6)
    lost = last[last.id == 5]
    assert lost[["e_axial", "e_circ", "e_radial"]].isna().all(axis=None)


def test_strain_plane_columns(tmp_path, capsys):
    g = np.mgrid[0:10, 0:8].reshape(2, -1).T * 2.0
    ref = np.column_stack([g, np.full(len(g), 300.0)])
    path = tmp_path / "p.csv"
    write_points_csv(PointSeries.from_arrays(np.stack([ref, ref * [1.01, 1, 1]])), path)
    out = tmp_path / "s.csv"
    code, _, _ = _run(["strain", "--points", str(path), "--surface", "plane", "-o", str(out), "--measure", "green"],
                      capsys)
    assert code == 0
    df = pd.read_csv(out)
    assert list(df.columns[-3:]) == ["e_xx", "e_yy", "e_xy"]
    assert np.allclose(df[df.frame == 1]["e_xx"], 0.5 * (1.01 ** 2 - 1))


@pytest.mark.parametrize("args, needle", [
    (["--surface", "plane", "--normal", "1,2"], "--normal"),
    (["--surface", "plane", "--spacing", "0"], "--spacing"),
    (["--surface", "cylinder", "--axis", "sideways"], "--axis"),
])
def test_strain_bad_options(tmp_path, capsys, args, needle):
    path = _points(tmp_path)
    code, _, err = _run(["strain", "--points", str(path), "-o", str(tmp_path / "s.csv"), *args], capsys)
    _assert_one_line_error(code, err, needle)
    assert not (tmp_path / "s.csv").exists()


@pytest.mark.parametrize("args, flag, value", [
    (["--surface", "sphere"], "--surface", "sphere"),
    (["--surface", "plane", "--measure", "true"], "--measure", "true"),
    (["--surface", "plane", "--weighting", "mean"], "--weighting", "mean"),
    (["--surface", "cylinder", "--radial", "sideways"], "--radial", "sideways"),
])
def test_strain_bad_choice_is_a_usage_error(tmp_path, capsys, args, flag, value):
    # A word outside an option's choices is a mistyped command line: exit 2, the flag, the value and the usage.
    path = _points(tmp_path)
    code, _, err = _run(["strain", "--points", str(path), "-o", str(tmp_path / "s.csv"), *args], capsys)
    _assert_one_line_error(code, err, f"'{flag}'", f"'{value}'", "Usage: pcstrain strain")
    assert code == 2
    assert not (tmp_path / "s.csv").exists()


def test_strain_bad_points_file(tmp_path, capsys):
    bad = tmp_path / "points.csv"
    bad.write_text("frame,id,X,Y,Z\n0,1,0,0,0\n1,7,0,0,0\n")
    code, _, err = _run(["strain", "--points", str(bad), "--surface", "plane", "-o", str(tmp_path / "s.csv")], capsys)
    _assert_one_line_error(code, err, "points.csv", "frame 1: id 7")
    code, _, err = _run(["strain", "--points", str(tmp_path / "absent.csv"), "--surface", "plane",
                         "-o", str(tmp_path / "s.csv")], capsys)
    _assert_one_line_error(code, err, "absent.csv")
