"""Hostile use of every command: mistyped command lines, outputs over inputs, options that do not
apply, unwritable places and interrupts. Each case either works or exits non-zero with a short
message, and an interrupted or failed command leaves its complete outputs or none of them.

Signals are sent for real: in-process (a hooked function sends this process SIGINT or SIGTERM at a
chosen point, so the handler that ``main`` installs does the work) or, where the process itself
matters (exit status, worker processes), to a child process.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

import pcstrain._atomic as atomic
from pcstrain.io.calibration import save_rig
from pcstrain.io.jsonio import write_json
from pcstrain.points import PointSeries
from pcstrain.io.points_files import read_series, write_points_csv
from test_cli_calibrate import _assert_one_line_error, _run

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


# ---------------------------------------------------------------- shared tiny inputs

@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Tiny inputs for every command: speckle images, a points series, a box and its cloud, a rig."""
    import trimesh
    from scipy.ndimage import gaussian_filter

    from pcstrain.synth.render import Plane, render
    from pcstrain.synth.rigs import CELL_SHEET, layout_rig
    from pcstrain.synth.speckle import Speckle

    d = tmp_path_factory.mktemp("hostile")
    noise = gaussian_filter(np.random.default_rng(0).random((80, 96)), 1.5)
    img = np.round(255 * (noise - noise.min()) / np.ptp(noise)).astype(np.uint8)
    cv2.imwrite(str(d / "ref.png"), img)
    cv2.imwrite(str(d / "cur.png"), np.roll(img, 1, axis=1))
    # 5 x 6 points, 3 frames, offset from the origin; point 3 lost in frame 2; ids beyond float precision.
    g = np.stack(np.meshgrid(np.arange(6.0) * 10 + 5, np.arange(5.0) * 10 + 5), -1).reshape(-1, 2)
    ref = np.column_stack([g, np.full(len(g), 3.0)])
    valid = np.ones((3, len(g)), bool)
    valid[2, 3] = False
    ids = 2 ** 53 + 1 + 2 * np.arange(len(g), dtype=np.int64)
    write_points_csv(PointSeries.from_arrays(np.stack([ref, ref * [1.01, 1, 1], ref * [1.02, 1, 1]]), ids, valid),
                     d / "points.csv")
    box = trimesh.creation.box(extents=(20, 30, 40))
    box.export(d / "box.stl")
    pts = box.sample(200, seed=1) + np.random.default_rng(1).normal(0, 0.02, (200, 3))
    pd.DataFrame(pts, columns=list("XYZ")).to_csv(d / "cloud.csv", index=False)
    keep = np.ones((2, len(pts)), bool)
    keep[1, :10] = False
    write_points_csv(PointSeries.from_arrays(np.stack([pts, pts + 0.01]), valid=keep), d / "boxpoints.csv")
    from pcstrain.io.clouds import write_ply

    write_ply(pts, {}, d / "cloud.ply")
    # A quarter-size stereo rig looking at a speckled plane moving 0.1 mm per frame.
    rig, R0, t0 = layout_rig(350.0, np.sqrt(230.0 ** 2 - 175.0 ** 2), np.radians(59.0), 450.0, (256, 192))
    speckle = Speckle.random(120, 100, radius=1.2, density=0.5, seed=5)
    rng = np.random.default_rng(0)
    (d / "rig").mkdir()
    for k in range(4):
        for name, cam in rig.cameras.items():
            plane = Plane(R0, R0 @ np.array([-60.0 + 0.1 * k, -50.0, 0.0]) + t0)
            cv2.imwrite(str(d / "rig" / f"{name}_{k}.png"), render(cam, plane, speckle.evaluate, rng=rng, supersample=2))
    save_rig(rig, d / "rig" / "calibration.json")
    fs = cv2.FileStorage(str(d / "stereo.yml"), cv2.FILE_STORAGE_WRITE)
    left, right = rig.cameras["left"], rig.cameras["right"]
    for key, val in (("M1", left.K), ("D1", left.dist[None]), ("M2", right.K), ("D2", right.dist[None]),
                     ("R", right.R), ("T", right.t[:, None])):
        fs.write(key, val)
    fs.write("imageSize", np.array(left.image_size, float))
    fs.release()
    write_json(CELL_SHEET, d / "sheet.json")
    return d


def _tree(folder):
    """Every path below ``folder``, relative, with the bytes of each file."""
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(Path(folder).rglob("*"))}


def _no_debris(folder):
    left = [p.name for p in Path(folder).rglob("*") if ".part" in p.name or p.name.endswith(".bak")]
    assert not left, left


def _signal_at(monkeypatch, target, name, sig, after=0):
    """Make ``target.name`` send this process ``sig`` on call number ``after + 1`` (as kill or Ctrl-C would)."""
    real = getattr(target, name)
    calls = {"n": 0}

    def hooked(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == after + 1:
            # main() must have put its handler in place, or this signal would end the test run.
            assert signal.getsignal(sig) not in (signal.SIG_DFL, signal.default_int_handler)
            os.kill(os.getpid(), sig)
        return real(*args, **kwargs)

    monkeypatch.setattr(target, name, hooked)


def _interrupted(code, err, sig):
    assert code == 128 + sig and "interrupted" in err and "Traceback" not in err, (code, err)


def _must_not_run(monkeypatch, target, name):
    def refuse(*args, **kwargs):
        raise AssertionError(f"{name} ran although the command should have been refused before any work")

    monkeypatch.setattr(target, name, refuse)


# ---------------------------------------------------------------- usage errors (each in its own process)

@pytest.mark.parametrize("argv, needle", [
    ([], "Commands:"),                                                       # no arguments: the help, exit 2
    (["nosuch"], "No such command"),
    (["dic"], "Missing argument"),
    (["dic", "a.png", "b.png"], "Missing option"),
    (["dic", "a.png", "b.png", "-o", "o.csv", "--step", "ten"], "--step"),
    (["dic", "a.png", "b.png", "-o"], "requires an argument"),
    (["dic", "a.png", "b.png", "c.png", "-o", "o.csv"], "unexpected extra argument"),
    (["strain", "--points", "p.csv", "--surface", "plane", "-o", "s.csv", "--bogus"], "No such option"),
    (["calibrate", "stereo", "--board"], "Usage: pcstrain calibrate stereo"),
    (["calibrate"], "Commands:"),
    (["report"], "Missing argument"),
])
def test_usage_errors_exit_2_with_usage(tmp_path, argv, needle):
    out = subprocess.run([sys.executable, "-m", "pcstrain", *argv], capture_output=True, text=True, env=ENV,
                         cwd=tmp_path, timeout=120)
    assert out.returncode == 2, out.stderr
    assert "Usage:" in out.stderr and needle in out.stderr
    assert "internal error" not in out.stderr and "Traceback" not in out.stderr
    if needle != "Commands:":  # a command line without a command gets the help
        assert len(out.stderr.strip().splitlines()) <= 3
    assert not list(tmp_path.iterdir())


def test_version_and_help(capsys):
    from pcstrain import __version__

    code, out, _ = _run(["--version"], capsys)
    assert code == 0 and out.strip() == f"pcstrain {__version__}"
    code, out, _ = _run(["dic", "--help"], capsys)
    # The strain definitions and units of the table, in the help.
    assert code == 0 and "(du/dy + dv/dx)/2" in out and "small (linear) strain" in out and "(px)" in out


def test_typer_is_in_the_tested_range():
    from importlib.metadata import version

    import tomllib

    pin = next(d for d in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
               if d.startswith("typer"))
    major, minor = (int(v) for v in version("typer").split(".")[:2])
    assert pin.startswith("typer>=0.29,<0.30") and (major, minor) == (0, 29)


# ---------------------------------------------------------------- dic

def test_dic_hostile(files, tmp_path, capsys, monkeypatch):
    ref, cur = files / "ref.png", files / "cur.png"
    before = ref.read_bytes()
    cases = [
        (["-o", str(ref)], "is also the input REF"),
        (["-o", str(tmp_path)], "is a folder"),
        (["-o", str(tmp_path / "missing" / "o.csv")], "does not exist"),
        (["-o", str(ref / "o.csv")], "does not exist"),
        (["-o", os.devnull], "not a regular file"),
        (["-o", str(tmp_path / "o.csv"), "--roi", "60,50,10,10"], "reversed"),
        (["-o", str(tmp_path / "o.csv"), "--step", "500", "--subset", "21"], "--step 500 is larger than the 96x80 image"),
        (["-o", str(tmp_path / "o.csv"), "--step", "70", "--subset", "21", "--roi", "10,10,60,60"], "region of interest"),
        (["-o", str(tmp_path / "o.csv"), "--order", "3"], "--order 3"),
        (["-o", str(tmp_path / "o.csv"), "--mask", str(files / "points.csv")], "points.csv"),
    ]
    link = tmp_path / "link.png"
    link.symlink_to(cur)
    cases.append((["-o", str(link)], "is also the input CUR"))
    for extra, needle in cases:
        code, _, err = _run(["dic", str(ref), str(cur), *extra], capsys)
        _assert_one_line_error(code, err, needle)
    assert ref.read_bytes() == before and link.resolve() == cur and not (tmp_path / "o.csv").exists()
    # Interrupted just as the table is put in place: no table (and an earlier one is kept, unchanged).
    args = ["dic", str(ref), str(cur), "-o", str(tmp_path / "o.csv"), "--subset", "21", "--step", "20"]
    for sig in (signal.SIGTERM, signal.SIGINT):
        with monkeypatch.context() as m:
            _signal_at(m, atomic._Journal, "before_replace", sig)
            _interrupted(*_run(args, capsys)[::2], sig)
        assert not (tmp_path / "o.csv").exists()
    assert _run(args, capsys)[0] == 0
    good = (tmp_path / "o.csv").read_bytes()
    with monkeypatch.context() as m:
        _signal_at(m, atomic._Journal, "before_replace", signal.SIGTERM)
        _interrupted(*_run(args + ["--step", "15"], capsys)[::2], signal.SIGTERM)
    assert (tmp_path / "o.csv").read_bytes() == good
    _no_debris(tmp_path)


# ---------------------------------------------------------------- strain

def test_strain_hostile(files, tmp_path, capsys, monkeypatch):
    pts = files / "points.csv"
    base = ["strain", "--points", str(pts), "--surface"]
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    (tmp_path / "s_frames").mkdir()
    inner = tmp_path / "s_frames" / "p.csv"
    inner.write_bytes(pts.read_bytes())
    cases = [
        (["plane", "-o", str(pts)], "is also the input --points"),
        (["plane", "-o", str(tmp_path / "points.pvd")], "writes this file twice"),
        (["plane", "-o", str(tmp_path)], "is a folder"),
        (["plane", "-o", str(blocker / "s.csv")], "a_file"),
        (["plane", "-o", str(tmp_path / "nope" / "s.csv")], "does not exist"),
        (["plane", "-o", str(tmp_path / "s.csv"), "--axis", "reference"], "--axis does not apply to --surface plane"),
        (["cylinder", "-o", str(tmp_path / "s.csv"), "--normal", "0,0,1"], "--normal does not apply"),
        (["dome", "-o", str(tmp_path / "s.csv")], "--surface"),
    ]
    import pcstrain.pipeline.strain as strain

    with monkeypatch.context() as m:
        _must_not_run(m, strain, "strain_series")
        for extra, needle in cases:
            code, _, err = _run(base + extra, capsys)
            _assert_one_line_error(code, err, needle)
    # An input inside the folder of VTPs the command writes.
    code, _, err = _run(["strain", "--points", str(inner), "--surface", "plane", "-o", str(tmp_path / "s.csv")], capsys)
    _assert_one_line_error(code, err, "s_frames")
    inner.unlink()
    (tmp_path / "s_frames").rmdir()
    import pcstrain.io.vtk as vtk

    args = base + ["plane", "-o", str(tmp_path / "s.csv")]
    before = _tree(tmp_path)
    for sig in (signal.SIGINT, signal.SIGTERM):
        with monkeypatch.context() as m:
            _signal_at(m, vtk, "surface_polydata", sig, after=1)  # strain.csv and frame 0's VTP already written
            _interrupted(*_run(args, capsys)[::2], sig)
        assert _tree(tmp_path) == before  # no strain.csv, VTPs, .pvd or frames folder
    assert _run(args, capsys)[0] == 0
    done = _tree(tmp_path)
    with monkeypatch.context() as m:
        _signal_at(m, vtk, "surface_polydata", signal.SIGTERM, after=2)
        _interrupted(*_run(args + ["--measure", "green"], capsys)[::2], signal.SIGTERM)
    assert _tree(tmp_path) == done  # the earlier complete set, byte for byte
    _no_debris(tmp_path)


def test_strain_files_for_other_tools(files, tmp_path, capsys):
    import pyvista as pv

    out = tmp_path / "s.csv"
    assert _run(["strain", "--points", str(files / "points.csv"), "--surface", "plane", "-o", str(out)], capsys)[0] == 0
    ids = pd.read_csv(files / "points.csv", dtype={"id": str}).id.unique()
    table = pd.read_csv(out, dtype={"id": str})
    assert set(table.id) == set(ids) and str(2 ** 53 + 1) in set(table.id)  # exact, no float round trip
    for k in range(3):
        mesh = pv.read(tmp_path / "s_frames" / f"frame_{k:05d}.vtp")
        P = np.asarray(mesh.points)
        assert np.all(np.isfinite(P)) and not np.any(np.all(P == 0, axis=1))  # no lost point at the origin
        assert mesh.n_points == (29 if k == 2 else 30)
        assert np.issubdtype(mesh.point_data["id"].dtype, np.integer)
        assert set(mesh.point_data["id"].astype(np.int64)) <= set(int(i) for i in ids)
    assert 2 ** 53 + 1 + 6 not in set(pv.read(tmp_path / "s_frames" / "frame_00002.vtp").point_data["id"])


# ---------------------------------------------------------------- cad-compare

def _strict(text):
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_cad_compare_hostile(files, tmp_path, capsys, monkeypatch):
    import pcstrain.cad.compare as cad

    mesh, cloud = files / "box.stl", files / "cloud.csv"
    base = ["cad-compare", "--mesh", str(mesh), "--points"]
    init = tmp_path / "init.txt"
    np.savetxt(init, np.eye(4))
    cases = [
        ([str(cloud), "-o", str(cloud)], "is also the input --points"),
        ([str(cloud), "-o", str(mesh)], "is also the input --mesh"),
        ([str(cloud), "-o", str(init), "--init", str(init)], "is also the input --init"),
        ([str(files / "cloud.ply"), "-o", str(tmp_path / "r.json"), "--frame", "1"], "--frame does not apply"),
        ([str(cloud), "-o", str(tmp_path / "r.json"), "--frame", "0"], "--frame does not apply"),
        ([str(cloud), "-o", str(tmp_path)], "is a folder"),
        ([str(cloud), "-o", str(tmp_path / "no" / "r.json")], "does not exist"),
        ([str(cloud), "-o", str(tmp_path / "cloud_distances.json")], None),  # fine: a different file
    ]
    with monkeypatch.context() as m:
        _must_not_run(m, cad, "compare")
        for extra, needle in cases:
            code, _, err = _run(base + extra, capsys)
            if needle is None:
                assert code != 0 and "should have been refused" in err  # it got as far as the work
            else:
                _assert_one_line_error(code, err, needle)
    # points.csv with --frame is fine; the report is strict JSON. (--init: no global search, quicker.)
    base = base[:-1] + ["--init", str(init), "--points"]
    out = tmp_path / "r.json"
    code, _, err = _run(base + [str(files / "boxpoints.csv"), "-o", str(out), "--frame", "1"], capsys)
    assert code == 0, err
    report = _strict(out.read_text())
    assert report["n_points"] == 190 and (tmp_path / "r_distances.vtp").is_file()
    done = _tree(tmp_path)
    import pcstrain.io.vtk as vtk

    for sig, target in ((signal.SIGINT, out), (signal.SIGTERM, tmp_path / "new.json")):
        with monkeypatch.context() as m:
            _signal_at(m, vtk, "write_scalar_cloud", sig)  # report.json written, the VTP not yet
            _interrupted(*_run(base + [str(cloud), "-o", str(target)], capsys)[::2], sig)
        assert _tree(tmp_path) == done  # the earlier report and VTP as they were; no new ones
    _no_debris(tmp_path)


def test_json_is_strict(tmp_path):
    path = write_json({"a": float("nan"), "b": [np.float64("inf"), np.int64(3)], "c": np.array([1.5, np.nan])},
                      tmp_path / "x.json")
    assert _strict(path.read_text()) == {"a": None, "b": [None, 3], "c": [1.5, None]}


# ---------------------------------------------------------------- reconstruct

def _recon(folder, out, *extra):
    return ["reconstruct", "--calibration", str(folder / "calibration.json"), "--left", str(folder / "left_*.png"),
            "--right", str(folder / "right_*.png"), "-o", str(out), "--step", "12", "--subset", "21", *extra]


def test_reconstruct_hostile(files, tmp_path, capsys, monkeypatch):
    import pcstrain.pipeline.run as stereo_series

    rig = files / "rig"
    out = tmp_path / "out"
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    # A calibration kept inside the output folder under a name the command writes.
    (tmp_path / "o2").mkdir()
    (tmp_path / "o2" / "settings.json").write_bytes((rig / "calibration.json").read_bytes())
    cal2 = ["reconstruct", "--calibration", str(tmp_path / "o2" / "settings.json"), "--left", str(rig / "left_*.png"),
            "--right", str(rig / "right_*.png"), "-o", str(tmp_path / "o2")]
    cases = [
        (_recon(rig, out, "--workers", "0"), "--workers 0"),
        (_recon(rig, blocker), "is a file, not a folder"),
        (_recon(rig, blocker / "out"), "a_file"),
        (_recon(rig, out, "--mode", "ptv")[:-6] + ["--mode", "ptv", "--order", "2"], "--order does not apply to --mode ptv"),
        (_recon(rig, out, "--reference", "previous", "--workers", "2"), "--workers does not apply"),
        (_recon(rig, out, "--roi", "200,150,10,10"), "reversed"),
        (cal2, "is also the input --calibration"),
        (_recon(rig, out, "--image", "left"), "--image"),
    ]
    with monkeypatch.context() as m:
        _must_not_run(m, stereo_series, "reconstruct_series")
        for argv, needle in cases:
            code, _, err = _run(argv, capsys)
            _assert_one_line_error(code, err, needle)
    # Images inside the folder of per-frame files.
    (out / "frames").mkdir(parents=True)
    for p in rig.glob("*_0.png"):
        (out / "frames" / p.name).write_bytes(p.read_bytes())
    code, _, err = _run(["reconstruct", "--calibration", str(rig / "calibration.json"), "--left",
                         str(out / "frames" / "left_*.png"), "--right", str(out / "frames" / "right_*.png"),
                         "-o", str(out)], capsys)
    _assert_one_line_error(code, err, "frames")
    for p in (out / "frames").iterdir():
        p.unlink()
    # Interrupted while the outputs are written: none of them, the per-frame results kept for the rerun.
    import pcstrain.io.clouds as clouds
    import pcstrain.pipeline.outputs as outputs

    with monkeypatch.context() as m:
        _signal_at(m, outputs, "atomic_write", signal.SIGTERM, after=2)  # frame 0's VTP and PLY written
        _interrupted(*_run(_recon(rig, out), capsys)[::2], signal.SIGTERM)
    left = sorted(p.name for p in out.rglob("*"))
    assert left == ["frame_00000.npz", "frame_00001.npz", "frame_00002.npz", "frame_00003.npz", "frames"], left
    code, _, err = _run(_recon(rig, out), capsys)
    assert code == 0, err
    series = read_series(out / "series.h5")
    # Per-frame PLY: the valid points of the frame, each with its integer id.
    head, _, body = (out / "frames" / "frame_00003.ply").read_bytes().partition(b"end_header\n")
    props = [line.split()[1:] for line in head.decode().splitlines() if line.startswith("property")]
    table = np.frombuffer(body, dtype=[(n, {"double": "<f8", "int": "<i4"}[t]) for t, n in props])
    assert ["int", "id"] in props and len(table) == series.valid[3].sum()
    assert np.array_equal(table["id"], series.ids[series.valid[3]])
    assert np.allclose(np.column_stack([table["x"], table["y"], table["z"]]), series.positions[3][series.valid[3]])
    _strict((out / "settings.json").read_text())
    assert clouds.read_cloud(out / "frames" / "frame_00003.ply").shape == (len(table), 3)
    _no_debris(tmp_path)


def test_reconstruct_sigterm_stops_dask_workers(files, tmp_path):
    psutil = pytest.importorskip("psutil")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "pcstrain", *_recon(files / "rig", out, "--workers", "2")[0:]],
                            env=ENV, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        kids = []
        while time.monotonic() < deadline and proc.poll() is None:
            kids = [k for k in psutil.Process(proc.pid).children(recursive=True)]
            if len(kids) >= 2:  # the local dask cluster's worker processes are up
                break
            time.sleep(0.05)
        assert proc.poll() is None and len(kids) >= 2, "the workers never started"
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 143, proc.stderr.read()
    gone, alive = psutil.wait_procs(kids, timeout=10)
    assert not alive, f"worker processes left running: {[k.pid for k in alive]}"
    names = {p.name for p in out.rglob("*")}
    assert "reconstructor.pkl" not in names and "points.csv" not in names and not any(".part" in n for n in names)


# ---------------------------------------------------------------- calibrate stereo / sheet / import

def test_calibrate_stereo_hostile(files, tmp_path, capsys, monkeypatch):
    import pcstrain.camera.boards as boards

    rig = files / "rig"
    base = ["calibrate", "stereo", "--board", "chessboard:9:6:10", "--left", str(rig / "left_*.png"), "--right"]
    cases = [
        ([str(rig / "right_*.png"), "-o", str(rig / "left_0.png")], "is also the input --left"),
        ([str(rig / "right_*.png"), "-o", str(rig / "right_2.png")], "is also the input --right"),
        ([str(rig / "right_[01].png"), "-o", str(tmp_path / "c.json")], "left 4, right 2"),
        ([str(tmp_path / "none*.png"), "-o", str(tmp_path / "c.json")], "none*.png"),
        ([str(rig / "right_*.png"), "-o", str(tmp_path)], "is a folder"),
        ([str(rig / "right_*.png"), "-o", str(tmp_path / "no" / "c.json")], "does not exist"),
        ([str(rig / "right_*.png"), "-o", str(tmp_path / "c.json"), "--board", "hexagons:3:3:1"], "hexagons"),
        ([str(rig / "right_*.png"), "-o", str(rig / ".." / "rig" / "left_1.png")], "is also the input --left"),
    ]
    with monkeypatch.context() as m:
        _must_not_run(m, boards, "calibrate_rig")
        for extra, needle in cases:
            code, _, err = _run(base + extra, capsys)
            _assert_one_line_error(code, err, needle)
    assert not (tmp_path / "c.json").exists()
    monkeypatch.setattr(boards, "calibrate_rig", lambda *a, **k: (__import__("pcstrain").load_rig(rig / "calibration.json"),
                                                                     _FakeReport()))
    _check_interrupt_keeps_previous(["calibrate", "stereo", "--board", "chessboard:9:6:10", "--left",
                                     str(rig / "left_*.png"), "--right", str(rig / "right_*.png")],
                                    tmp_path, capsys, monkeypatch)


class _FakeReport:
    rms_px = 0.1
    view_names = ["a"]

    def lines(self):
        return ["x"]


def _check_interrupt_keeps_previous(argv, tmp_path, capsys, monkeypatch):
    """SIGINT and SIGTERM as the output is put in place: no new file, and an existing one unchanged."""
    out = tmp_path / "c.json"
    for sig in (signal.SIGINT, signal.SIGTERM):
        with monkeypatch.context() as m:
            _signal_at(m, atomic._Journal, "before_replace", sig)
            _interrupted(*_run(argv + ["-o", str(out)], capsys)[::2], sig)
        assert not out.exists()
    code, _, err = _run(argv + ["-o", str(out)], capsys)
    assert code == 0, err
    good = out.read_bytes()
    _strict(good.decode())
    with monkeypatch.context() as m:
        _signal_at(m, atomic._Journal, "before_replace", signal.SIGTERM)
        _interrupted(*_run(argv + ["-o", str(out)], capsys)[::2], signal.SIGTERM)
    assert out.read_bytes() == good
    _no_debris(tmp_path)


def test_calibrate_sheet_hostile(files, tmp_path, capsys, monkeypatch):
    import pcstrain.camera.sheet as sheet

    img = files / "ref.png"
    base = ["calibrate", "sheet", "--sheet", str(files / "sheet.json")]
    cases = [
        (["--image", f"a={img}", "-o", str(files / "sheet.json")], "is also the input --sheet"),
        (["--image", f"a={img}", "-o", str(img)], f"is also the input --image a={img}"),
        (["--image", f"a={img}", "-o", str(tmp_path)], "is a folder"),
        (["--image", f"a={img}", "-o", str(tmp_path / "no" / "c.json")], "does not exist"),
        (["--image", str(img), "-o", str(tmp_path / "c.json")], "CAMERA=IMAGE"),
        (["--image", f"a={img}", "--image", f"a={img}", "-o", str(tmp_path / "c.json")], "given twice"),
        (["--image", f"a={img}", "--cell", "70,80", "-o", str(tmp_path / "c.json")], "--cell"),
        (["--image", f"a={img}", "-o", str(tmp_path / "c.json"), "--sheet", str(tmp_path / "none.json")], "none.json"),
    ]
    with monkeypatch.context() as m:
        _must_not_run(m, sheet, "calibrate_sheet_image")
        for extra, needle in cases:
            code, _, err = _run(base + extra, capsys)
            _assert_one_line_error(code, err, needle)
    from pcstrain.io.calibration import load_rig

    cam = load_rig(files / "rig" / "calibration.json").cameras["left"]
    fit = type("Fit", (), {"camera": cam, "rms_px": 0.1})
    det = type("Det", (), {"n": 10, "dropped": 0})
    monkeypatch.setattr(sheet, "calibrate_sheet_image", lambda *a, **k: (fit, det))
    _check_interrupt_keeps_previous(base + ["--image", f"a={img}", "--cell", "70,80,1.49,1.33"], tmp_path, capsys,
                                    monkeypatch)


def test_calibrate_import_hostile(files, tmp_path, capsys, monkeypatch):
    src = files / "stereo.yml"
    link = tmp_path / "link.yml"
    link.symlink_to(src)
    (tmp_path / "junk.xml").write_text("<nothing/>")
    cases = [
        ([str(src), "-o", str(src)], "is also the input FILE"),
        ([str(link), "-o", str(src)], "is also the input FILE"),
        ([str(src), "-o", str(link)], "is also the input FILE"),
        ([str(src), "-o", str(tmp_path)], "is a folder"),
        ([str(src), "-o", str(tmp_path / "no" / "c.json")], "does not exist"),
        ([str(src), "-o", str(tmp_path / "c.json"), "--image-size", "big"], "--image-size"),
        ([str(tmp_path / "none.yml"), "-o", str(tmp_path / "c.json")], "none.yml"),
        ([str(tmp_path / "junk.xml"), "-o", str(tmp_path / "c.json")], "junk.xml"),
    ]
    for extra, needle in cases:
        code, _, err = _run(["calibrate", "import", *extra], capsys)
        _assert_one_line_error(code, err, needle)
    assert src.read_text().startswith("%YAML")
    _check_interrupt_keeps_previous(["calibrate", "import", str(src)], tmp_path, capsys, monkeypatch)


# ---------------------------------------------------------------- report and demo

def test_report_hostile(files, tmp_path, capsys, monkeypatch):
    res = tmp_path / "res"
    res.mkdir()
    (res / "t.csv").write_text("frame,q\n0,1\n")
    cases = [
        (["report", str(tmp_path / "none")], "none"),
        (["report", str(files / "points.csv")], "points.csv"),
        (["report", str(tmp_path / "empty_dir_missing")], "empty_dir_missing"),
    ]
    for argv, needle in cases:
        code, _, err = _run(argv, capsys)
        _assert_one_line_error(code, err, needle)
    for argv in (["report", str(res), "--title"], ["report", str(res), str(res)], ["report", "--bogus", str(res)]):
        code, _, err = _run(argv, capsys)
        assert code == 2 and "Usage:" in err and "internal error" not in err
    for sig in (signal.SIGINT, signal.SIGTERM):
        with monkeypatch.context() as m:
            _signal_at(m, atomic._Journal, "before_replace", sig)
            _interrupted(*_run(["report", str(res)], capsys)[::2], sig)
        assert sorted(p.name for p in res.iterdir()) == ["t.csv"]
    assert _run(["report", str(res), "--title", "x"], capsys)[0] == 0 and (res / "report.html").is_file()
    _no_debris(res)


def test_demo_hostile(tmp_path, capsys, monkeypatch):
    import pcstrain.pipeline.demo as demo

    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for argv, needle in ((["demo", str(blocker)], "is a file, not a folder"),
                         (["demo", str(blocker / "sub")], "a_file")):
        with monkeypatch.context() as m:
            _must_not_run(m, demo, "triaxial_rig")
            _assert_one_line_error(*_run(argv, capsys)[::2], needle)
    for argv in (["demo", "a", "b"], ["demo", "--bogus"], ["demo", "--quiet"]):
        code, _, err = _run(argv, capsys)
        assert code == 2 and "Usage:" in err
    # Interrupted once the output folders and sheet.json are written: nothing is left.
    out = tmp_path / "new" / "demo"
    for sig in (signal.SIGINT, signal.SIGTERM):
        with monkeypatch.context() as m:
            _signal_at(m, demo, "sheet_images", sig)
            _interrupted(*_run(["demo", str(out)], capsys)[::2], sig)
        assert not (tmp_path / "new").exists()
    # Over an earlier run's folder (and the user's own file in it): all of it as it was.
    out.mkdir(parents=True)
    (out / "sheet.json").write_text("earlier")
    (out / "mine.txt").write_text("mine")
    before = _tree(tmp_path)
    with monkeypatch.context() as m:
        _signal_at(m, demo, "sheet_images", signal.SIGTERM)
        _interrupted(*_run(["demo", str(out)], capsys)[::2], signal.SIGTERM)
    assert _tree(tmp_path) == before
    # A failure half-way (here: a bug) removes what the run wrote, like an interrupt.
    monkeypatch.setattr(demo, "sheet_images", lambda *a, **k: 1 / 0)
    code, _, err = _run(["demo", str(out)], capsys)
    assert code == 3 and "internal error" in err and _tree(tmp_path) == before
    _no_debris(tmp_path)
