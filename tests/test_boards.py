"""Board calibration against rendered boards with known cameras, and OpenCV's sample set."""
import glob

import cv2
import numpy as np
import pytest

from pcstrain.camera.boards import (BoardSpec, calibrate_camera, calibrate_stereo, detect, object_points,
                                    parse_board)
from pcstrain.camera.model import Camera
from pcstrain.errors import InputError
from pcstrain.io.images import read_grey_u8
from pcstrain.synth.boards import board_pattern, look_at_pose
from pcstrain.synth.render import Plane, render

from conftest import shared


@pytest.mark.slow
def test_stereo_calibration_meets_accuracy_floors(stereo_board_views):
    truth, spec, left, right = stereo_board_views
    rig, report = calibrate_stereo(spec, left, right)
    assert report.rms_px < 0.05
    for name in ("left", "right"):
        est, true = rig.cameras[name], truth.cameras[name]
        assert abs(est.K[0, 0] / true.K[0, 0] - 1) < 0.0005
        assert abs(est.K[1, 1] / true.K[1, 1] - 1) < 0.0005
        assert np.linalg.norm(est.K[:2, 2] - true.K[:2, 2]) < 0.3
    assert abs(rig.baseline() / truth.baseline() - 1) < 0.0002
    # The world frame is the left camera's.
    assert np.allclose(rig.cameras["left"].R, np.eye(3)) and np.allclose(rig.cameras["left"].t, 0)
    assert np.allclose(rig.cameras["right"].R, truth.cameras["right"].R, atol=2e-4)


@pytest.mark.slow
def test_detected_corners_are_subpixel_accurate(stereo_board_views):
    truth, spec, left, _ = stereo_board_views
    # Re-render one pose to know where its corners truly are.
    cam = truth.cameras["left"]
    R, t = look_at_pose(np.zeros(3), np.array([10.0, -5.0, 420.0]), (25.0, -20.0), 8.0,
                        object_points(spec)[:, :2].mean(axis=0))
    img = render(cam, Plane(R, t), board_pattern(spec), rng=np.random.default_rng(3), noise=0.5)
    det = detect(spec, img)
    true = cam.project(object_points(spec) @ R.T + t)
    err = np.linalg.norm(det.image_points - true, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.03


def test_outlier_view_is_rejected_and_blank_view_skipped(stereo_board_views):
    _, spec, left, _ = stereo_board_views
    views = [v.copy() for v in left[:8]]
    h, w = views[2].shape
    # A view whose pixels are stretched 2 % sideways cannot fit the other views' camera.
    M = np.array([[1.02, 0, -0.01 * w], [0, 1, 0]])
    views[2] = cv2.warpAffine(views[2], M, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    views.append(np.full_like(views[0], 128))
    names = [f"v{k}" for k in range(len(views))]
    cam, report = calibrate_camera(spec, views, names)
    assert report.rejected == ["v2"]
    assert report.skipped == ["v8"]
    assert "v2" not in report.view_names and report.rms_px < 0.05


def test_too_few_views_is_an_error(stereo_board_views):
    _, spec, left, _ = stereo_board_views
    blank = np.full_like(left[0], 200)
    with pytest.raises(InputError, match="only 2 usable views"):
        calibrate_camera(spec, [left[0], left[1], blank, blank])


def test_images_of_different_sizes_are_an_error(stereo_board_views):
    _, spec, left, _ = stereo_board_views
    with pytest.raises(InputError, match="odd.png: image is"):
        calibrate_camera(spec, [left[0], left[1][:-4]], ["a.png", "odd.png"])


@pytest.mark.parametrize("text, kind", [("chessboard:9:6:25", "chessboard"), ("circles:7:5:10", "circles"),
                                        ("acircles:4:11:20", "acircles"), ("charuco:7:5:20:15", "charuco"),
                                        ("charuco:7:5:20:15:DICT_4X4_50", "charuco")])
def test_board_specs_parse(text, kind):
    spec = parse_board(text)
    assert spec.kind == kind and len(object_points(spec)) > 0


@pytest.mark.parametrize("text", ["chessboard:9:6", "square:9:6:25", "chessboard:a:6:25", "chessboard:9:6:-1",
                                  "charuco:7:5:20:25", "charuco:7:5:20"])
def test_bad_board_specs_are_one_line_errors(text):
    with pytest.raises(InputError) as info:
        parse_board(text)
    assert "\n" not in str(info.value)


def _mono_views(spec: BoardSpec, n: int = 8):
    cam = Camera(K=[[900, 0, 399.5], [0, 900, 299.5], [0, 0, 1]], dist=[-0.1, 0.05, 0, 0, 0], image_size=(800, 600))
    rng = np.random.default_rng(7)
    pattern = board_pattern(spec)
    centre = object_points(spec)[:, :2].mean(axis=0)
    views = []
    for _ in range(n):
        R, t = look_at_pose(np.zeros(3), np.array([rng.uniform(-20, 20), rng.uniform(-15, 15), 330.0]),
                            (rng.uniform(-30, 30), rng.uniform(-30, 30)), rng.uniform(-15, 15), centre)
        views.append(render(cam, Plane(R, t), pattern, rng=rng, supersample=2))
    return cam, views


@pytest.mark.slow
@pytest.mark.parametrize("text", ["acircles:4:11:14", "circles:9:6:18", "charuco:9:7:20:15"])
def test_circle_grids_and_charuco_calibrate(text):
    spec = parse_board(text)
    truth, views = _mono_views(spec)
    cam, report = calibrate_camera(spec, views, flags=cv2.CALIB_FIX_K3)
    assert len(report.view_names) >= 6
    assert report.rms_px < 0.2
    assert abs(cam.K[0, 0] / truth.K[0, 0] - 1) < 0.003


def test_opencv_sample_stereo_set():
    folder = shared("opencv_stereo_chessboard_left_right") / "images"
    left = sorted(glob.glob(str(folder / "left*.jpg")))
    right = sorted(glob.glob(str(folder / "right*.jpg")))
    rig, report = calibrate_stereo(parse_board("chessboard:9:6:1"), [read_grey_u8(f) for f in left],
                                   [read_grey_u8(f) for f in right])
    assert len(left) == 13 and not report.skipped and not report.rejected
    assert len(report.view_names) == 13
    assert report.rms_px <= 0.45
    # OpenCV's own run on this set: fx ~536, baseline ~3.34 squares.
    assert rig.cameras["left"].K[0, 0] == pytest.approx(536.1, rel=0.01)
    assert rig.baseline() == pytest.approx(3.345, rel=0.01)


@pytest.mark.slow
def test_dice_rendered_checkerboard_set_matches_gold():
    import xml.etree.ElementTree as ET

    folder = shared("dice_sim_stereo_checkerboard_cal")
    left = sorted(glob.glob(str(folder / "images" / "*_0.jpeg")))[::2]  # 11 of the 21 pairs: enough views
    right = sorted(glob.glob(str(folder / "images" / "*_1.jpeg")))[::2]
    rig, report = calibrate_stereo(parse_board("chessboard:12:8:5"), [read_grey_u8(f) for f in left],
                                   [read_grey_u8(f) for f in right])
    gold = {}
    for lst in ET.parse(folder / "cal" / "sim_checkerboard_cal_gold.xml").getroot().findall("ParameterList"):
        gold[lst.get("name")] = {p.get("name"): p.get("value") for p in lst.findall("Parameter")}
    for idx, name in ((0, "left"), (1, "right")):
        g = {k: float(v) for k, v in gold[f"CAMERA {idx}"].items() if k in ("FX", "FY", "CX", "CY")}
        K = rig.cameras[name].K
        assert K[0, 0] == pytest.approx(g["FX"], rel=0.002)
        assert K[1, 1] == pytest.approx(g["FY"], rel=0.002)
        assert K[0, 2] == pytest.approx(g["CX"], rel=0.002)
        assert K[1, 2] == pytest.approx(g["CY"], rel=0.002)
    T = np.array([float(gold["CAMERA 1"][k]) for k in ("TX", "TY", "TZ")])
    assert np.linalg.norm(rig.cameras["right"].t - T) < 0.002 * np.linalg.norm(T)


def test_corners_next_to_the_image_border_are_refined_inside_it():
    """A chessboard whose first corner column lies 5.5 px from the image's left edge (square-on,
    pinhole 640 x 480, 2x supersampled, 0.5 grey-level noise): the refinement window shrinks to
    fit there instead of reaching into the padding, which biased those corners by 0.16 px (2.3 px
    through a 90-degree lens)."""
    spec = parse_board("chessboard:7:5:10")
    obj = object_points(spec)
    R, t = look_at_pose(np.zeros(3), np.array([0.0, 0.0, 300.0]), (10.0, -8.0), 3.0, obj[:, :2].mean(axis=0))
    uv = Camera(K=[[1200, 0, 320], [0, 1200, 240], [0, 0, 1]], image_size=(640, 480)).project(obj @ R.T + t)
    cam = Camera(K=[[1200, 0, 325.5 - uv[:, 0].min()], [0, 1200, 240], [0, 0, 1]], image_size=(640, 480))
    img = render(cam, Plane(R, t), board_pattern(spec), rng=np.random.default_rng(3), noise=0.5, supersample=2)
    det = detect(spec, img)
    true = cam.project(obj @ R.T + t)
    assert true[:, 0].min() == pytest.approx(5.5) and len(det.ids) == len(obj)
    assert np.abs(det.image_points - true[det.ids]).max() < 0.08  # 0.04 measured, the rest of the board's


def test_plane_views_traced_in_each_boards_box_equal_the_whole_image():
    """Evaluating each pose's pattern only where its sheet projects (fisheye lens, a board cut by
    the image's edge among them) changes no pixel."""
    from pcstrain.synth.boards import board_sheet, render_plane_views
    from pcstrain.synth.rigs import wide_angle_camera

    spec = parse_board("chessboard:5:4:10")
    cam = wide_angle_camera("fisheye", 180.0, (320, 256))
    centre = object_points(spec)[:, :2].mean(axis=0)
    poses = [look_at_pose(np.zeros(3), np.array(p), (20.0, -10.0), 5.0, centre)
             for p in ([0.0, 0.0, 150.0], [-120.0, 60.0, 120.0], [100.0, 0.0, 100.0])]
    whole = render_plane_views(cam, poses, board_pattern(spec))
    boxed = render_plane_views(cam, poses, board_pattern(spec), sheet=board_sheet(spec))
    assert all(np.array_equal(a, b) for a, b in zip(whole, boxed))
    assert all(np.ptp(a) > 100 for a in whole) and all(np.mean(a == 60.0) > 0.85 for a in whole)
