"""The calibrate commands: results on disk, and one-line errors for bad input."""
import json
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

from pcstrain.cli import main
from pcstrain.synth.rigs import CELL_SHEET


def _run(argv, capsys):
    code = 0
    try:
        main(argv)
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def board_folder(tmp_path_factory, stereo_board_views):
    _, _, left, right = stereo_board_views
    folder = tmp_path_factory.mktemp("boards")
    for k, (a, b) in enumerate(zip(left, right)):
        cv2.imwrite(str(folder / f"left_{k:02d}.png"), a)
        cv2.imwrite(str(folder / f"right_{k:02d}.png"), b)
    return folder


def test_calibrate_stereo_writes_calibration(board_folder, tmp_path, stereo_board_views):
    truth = stereo_board_views[0]
    out = tmp_path / "calibration.json"
    proc = subprocess.run([sys.executable, "-m", "pcstrain", "calibrate", "stereo", "--board", "chessboard:11:8:15",
                           "--left", str(board_folder / "left_*.png"), "--right", str(board_folder / "right_*.png"),
                           "-o", str(out), "--debug-dir", str(tmp_path / "dbg")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "stereo RMS" in proc.stdout.splitlines()[-1]
    assert "epipolar error left-right: RMS" in proc.stdout
    assert (tmp_path / "dbg" / "epipolar.png").is_file() and (tmp_path / "dbg" / "reprojection.png").is_file()
    data = json.loads(out.read_text())
    assert set(data["cameras"]) == {"left", "right"} and data["rms_px"] < 0.05
    assert np.linalg.norm(data["cameras"]["right"]["t"]) == pytest.approx(truth.baseline(), rel=2e-4)


def test_calibrate_sheet_and_import(tmp_path, capsys, cell_sheet_images):
    _, _, images = cell_sheet_images
    (tmp_path / "sheet.json").write_text(json.dumps(CELL_SHEET))
    for name, img in images.items():
        cv2.imwrite(str(tmp_path / f"{name}.png"), img)
    out = tmp_path / "calibration.json"
    code, stdout, _ = _run(["calibrate", "sheet", "--sheet", str(tmp_path / "sheet.json"),
                            "--image", f"left={tmp_path / 'left.png'}", "--image", f"right={tmp_path / 'right.png'}",
                            "--cell", "70,80,1.49,1.33", "-o", str(out)], capsys)
    assert code == 0
    # Dots near the cylinder's silhouette, squeezed, are found but not labelled coherently: the count is said.
    assert re.search(r"^left: \d+ targets \(\d+ more dots found but left unlabelled\), RMS", stdout, re.M)
    data = json.loads(out.read_text())
    assert list(data["cameras"]) == ["left", "right"]
    assert data["cell"]["r_inner"] == 70 and data["cell"]["n_outside"] == 1.0


def _assert_one_line_error(code, err, *needles):
    assert code != 0
    lines = err.strip().splitlines()
    assert 1 <= len(lines) <= 3 and "Traceback" not in err
    for needle in needles:
        assert needle in err


def test_bad_lens_is_a_usage_error(tmp_path, capsys):
    code, _, err = _run(["calibrate", "stereo", "--board", "chessboard:9:6:10", "--left", str(tmp_path / "l*.png"),
                         "--right", str(tmp_path / "r*.png"), "-o", str(tmp_path / "c.json"), "--lens", "fish"], capsys)
    _assert_one_line_error(code, err, "'--lens'", "'fish'", "Usage: pcstrain calibrate stereo")
    assert code == 2 and not (tmp_path / "c.json").exists()


@pytest.mark.parametrize("command, choices", [
    (["calibrate", "stereo"], ["<standard|rational|fisheye>"]),
    (["reconstruct"], ["<dic|ptv|hybrid>", "<first|previous>"]),
    (["strain"], ["<plane|cylinder>", "<stretch|green|log|small>", "<frame|reference>", "<plain|area>", "<hoop|axis>"]),
    (["triaxial"], ["<stretch|green|log|small>"]),
])
def test_help_lists_the_choices(capsys, command, choices):
    code, out, _ = _run([*command, "--help"], capsys)
    assert code == 0 and all(c in out for c in choices), out


def test_empty_glob(tmp_path, capsys):
    code, _, err = _run(["calibrate", "stereo", "--board", "chessboard:9:6:10", "--left", str(tmp_path / "none*.png"),
                         "--right", str(tmp_path / "none*.png"), "-o", str(tmp_path / "c.json")], capsys)
    _assert_one_line_error(code, err, "none*.png", "no left images")
    assert not (tmp_path / "c.json").exists()


def test_bad_board_spec(board_folder, tmp_path, capsys):
    code, _, err = _run(["calibrate", "stereo", "--board", "chessboard:9", "--left", str(board_folder / "left_*.png"),
                         "--right", str(board_folder / "right_*.png"), "-o", str(tmp_path / "c.json")], capsys)
    _assert_one_line_error(code, err, "chessboard:9")


def test_unreadable_image(board_folder, tmp_path, capsys):
    bad = tmp_path / "imgs"
    bad.mkdir()
    for k in range(4):
        (bad / f"left_{k}.png").write_bytes(b"\x89PNG not really")
        (bad / f"right_{k}.png").write_bytes((board_folder / f"right_{k:02d}.png").read_bytes())
    code, _, err = _run(["calibrate", "stereo", "--board", "chessboard:11:8:15", "--left", str(bad / "left_*.png"),
                         "--right", str(bad / "right_*.png"), "-o", str(tmp_path / "c.json")], capsys)
    _assert_one_line_error(code, err, "left_0.png", "not a readable image")
    assert not (tmp_path / "c.json").exists()


def test_mismatched_sizes_within_a_camera(board_folder, tmp_path, capsys):
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for k in range(5):
        a = cv2.imread(str(board_folder / f"left_{k:02d}.png"), cv2.IMREAD_GRAYSCALE)
        if k == 3:
            a = a[:-10]
        cv2.imwrite(str(mixed / f"left_{k}.png"), a)
        (mixed / f"right_{k}.png").write_bytes((board_folder / f"right_{k:02d}.png").read_bytes())
    code, _, err = _run(["calibrate", "stereo", "--board", "chessboard:11:8:15", "--left", str(mixed / "left_*.png"),
                         "--right", str(mixed / "right_*.png"), "-o", str(tmp_path / "c.json")], capsys)
    _assert_one_line_error(code, err, "left_3.png")


def test_missing_sheet_key_and_bad_image_spec(tmp_path, capsys):
    d = dict(CELL_SHEET)
    d.pop("pitch_z_mm")
    (tmp_path / "sheet.json").write_text(json.dumps(d))
    code, _, err = _run(["calibrate", "sheet", "--sheet", str(tmp_path / "sheet.json"), "--image", "a=b.png",
                         "-o", str(tmp_path / "c.json")], capsys)
    _assert_one_line_error(code, err, "sheet.json", "pitch_z_mm")
    (tmp_path / "sheet.json").write_text(json.dumps(CELL_SHEET))
    code, _, err = _run(["calibrate", "sheet", "--sheet", str(tmp_path / "sheet.json"), "--image", "nameonly",
                         "-o", str(tmp_path / "c.json")], capsys)
    _assert_one_line_error(code, err, "nameonly", "CAMERA=IMAGE")


def test_import_missing_file_and_unknown_option(tmp_path, capsys):
    code, _, err = _run(["calibrate", "import", str(tmp_path / "nope.xml"), "-o", str(tmp_path / "c.json")], capsys)
    _assert_one_line_error(code, err, "nope.xml")
    code, _, err = _run(["calibrate", "import", "--frobnicate"], capsys)
    _assert_one_line_error(code, err, "frobnicate")


def test_missing_output_folder(tmp_path, capsys):
    src = tmp_path / "stereo.yml"
    fs = cv2.FileStorage(str(src), cv2.FILE_STORAGE_WRITE)
    for key in ("M1", "M2"):
        fs.write(key, np.array([[1000.0, 0, 320], [0, 1000, 240], [0, 0, 1]]))
    for key in ("D1", "D2"):
        fs.write(key, np.zeros((1, 5)))
    fs.write("R", np.eye(3))
    fs.write("T", np.array([[-100.0], [0], [0]]))
    fs.write("imageSize", np.array([640.0, 480.0]))
    fs.release()
    code, out, err = _run(["calibrate", "import", str(src), "-o", str(tmp_path / "c.json")], capsys)
    assert code == 0 and "baseline 100.000 mm" in out
    code, _, err = _run(["calibrate", "import", str(src), "-o", str(tmp_path / "no" / "dir" / "c.json")], capsys)
    _assert_one_line_error(code, err, "output folder does not exist")


@pytest.mark.parametrize("command", [["stereo", "--left", "{d}/l_*.png", "--right", "{d}/r_*.png"],
                                     ["rig", "--image", "left={d}/l_*.png", "--image", "right={d}/r_*.png"]])
def test_every_lens_model_goes_through_the_bundle(tmp_path, capsys, monkeypatch, command):
    """calibrate stereo and calibrate rig hand --lens to the one bundle-adjusted calibration."""
    from pcstrain.camera import boards
    from pcstrain.camera.boards import CalibrationReport
    from pcstrain.synth.rigs import wide_angle_stereo_rig

    for k in range(4):
        for side in "lr":
            cv2.imwrite(str(tmp_path / f"{side}_{k}.png"), np.zeros((8, 8), np.uint8))
    seen = []

    def fake(spec, images, names, **kw):
        seen.append((list(images), kw["lens"]))
        return wide_angle_stereo_rig(kw["lens"]), CalibrationReport(0.01, ["v"], [0.01])

    monkeypatch.setattr(boards, "calibrate_rig", fake)
    out = tmp_path / "c.json"
    argv = ["calibrate", *[a.format(d=tmp_path) for a in command], "--board", "chessboard:9:6:10", "-o", str(out),
            "--lens", "fisheye"]
    code, _, err = _run(argv, capsys)
    assert code == 0, err
    assert seen == [(["left", "right"], "fisheye")]
    assert json.loads(out.read_text())["cameras"]["right"]["model"] == "fisheye"
