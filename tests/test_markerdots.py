"""Marker-dot plates seen in part: detection, labels, stereo floors in both polarities, CLI messages."""
import json

import cv2
import numpy as np
import pytest

from pcstrain.camera.boards import (BoardNotFound, Detection, calibrate_detections, calibrate_stereo, find_board,
                                    grid_ids, parse_board, target_points)
from pcstrain.camera.model import Camera
from pcstrain.camera.markerdots import find_dots
from pcstrain.camera.sheet import projected_disc_bias
from pcstrain.synth.boards import markerdot_pattern, photograph, plate_poses, render_plane_views
from pcstrain.synth.rigs import look_at

from test_cli_calibrate import _run

SPEC = parse_board("markerdots:10:4:3")
EXTENT = (-12, 12, -8, 8)  # 25 x 17 dots, pitch 10 mm, 5 mm dots
DARK, BRIGHT = 25.0, 190.0


def _pair(scale: float = 1.0):
    """The stereo pair, 1920x1200 (or ``scale`` times that, focal lengths and principal points alike)."""
    aim = np.array([0.0, 0.0, 450.0])
    cams = []
    for x, K, dist in ((-100.0, [[3500, 0, 955], [0, 3501, 605], [0, 0, 1]], [-0.08, 0.12, 0.0003, -0.0002, 0]),
                       (100.0, [[3550, 0, 965], [0, 3549, 595], [0, 0, 1]], [-0.06, 0.08, -0.0002, 0.0003, 0])):
        R, t = look_at([x, 0.0, 0.0], aim, up=(0, -1, 0))
        K = np.array(K, float) * [[scale, 1, scale], [1, scale, scale], [1, 1, 1]]
        cams.append(Camera(K=K, dist=dist, R=R, t=t, image_size=(round(1920 * scale), round(1200 * scale))))
    return cams, aim


@pytest.fixture(scope="module")
def plate_views():
    """Noise-free 1920x1200 renders of 5 partial views per camera (black dots on white)."""
    cams, aim = _pair()
    poses = plate_poses(np.array([c.center for c in cams]), aim, 5, np.random.default_rng(2))
    pattern = markerdot_pattern(SPEC, EXTENT, dot_mm=5.0)
    return cams, poses, [render_plane_views(c, poses, pattern, dark=DARK, bright=BRIGHT) for c in cams]


def _photos(renders, white_on_black: bool, seed: int):
    """Lighting gradient +-30 %, blur 0.8 px, noise, JPEG 90; the other polarity is the same plate in negative."""
    rng = np.random.default_rng(seed)
    return [[photograph(DARK + BRIGHT - r if white_on_black else r, rng) for r in cam] for cam in renders]


@pytest.mark.slow  # minutes of rendering (the 1920x1200 views): `make test-all`, not CI
def test_views_are_partial(plate_views):
    cams, poses, _ = plate_views
    j, i = np.mgrid[EXTENT[2]:EXTENT[3] + 1, EXTENT[0]:EXTENT[1] + 1]
    X = np.column_stack([i.ravel() * 10.0, j.ravel() * 10.0, np.zeros(i.size)])
    for cam in cams:
        for R, t in poses:
            uv = cam.project(X @ R.T + t)
            inside = np.all((uv > 0) & (uv < [1920, 1200]), axis=1)
            assert 0.4 < inside.mean() < 0.8


@pytest.mark.slow  # minutes of rendering (the 1920x1200 views): `make test-all`, not CI
@pytest.mark.parametrize("white_on_black", [False, True])
def test_detected_dots_are_labelled_and_subpixel(plate_views, white_on_black):
    cams, poses, renders = plate_views
    img = _photos([renders[0][:1]], white_on_black, 7)[0][0]
    det = find_board(SPEC, img)
    R, t = poses[0]
    X = target_points(SPEC, det.ids)
    cam = cams[0]
    pos = lambda a, b: np.column_stack([a, b, np.zeros_like(a)]) @ R.T + t  # noqa: E731
    true = cam.project(X @ R.T + t) + projected_disc_bias(cam, pos, X[:, :2], np.full(len(X), 5.0))
    err = np.linalg.norm(det.image_points - true, axis=1)
    assert len(det.ids) > 150 and err.max() < 0.25  # every label right (a wrong one is 87 px off)
    assert np.sqrt(np.mean(err ** 2)) < 0.06


@pytest.mark.slow  # minutes of rendering (the 1920x1200 views): `make test-all`, not CI
@pytest.mark.parametrize("white_on_black", [False, True])
def test_stereo_floors(plate_views, white_on_black):
    cams, _, renders = plate_views
    left, right = _photos(renders, white_on_black, 11 + white_on_black)
    rig, report = calibrate_stereo(SPEC, left, right)
    assert report.rms_px <= 0.1 and len(report.view_names) == 5
    R0, t0 = cams[0].R, cams[0].t
    for est, true in zip(rig.cameras.values(), cams):
        assert abs(est.K[0, 0] / true.K[0, 0] - 1) < 0.001 and abs(est.K[1, 1] / true.K[1, 1] - 1) < 0.001
        assert np.linalg.norm(est.K[:2, 2] - true.K[:2, 2]) < 2.0
    R_rel, t_rel = cams[1].R @ R0.T, cams[1].t - cams[1].R @ R0.T @ t0
    right_est = rig.cameras["right"]
    assert abs(np.linalg.norm(right_est.t) / np.linalg.norm(t_rel) - 1) < 0.001
    angle = np.degrees(np.arccos(np.clip((np.trace(right_est.R.T @ R_rel) - 1) / 2, -1, 1)))
    assert angle < 0.02
    sigma = rig.extra["sigma"]["right"]
    assert set(sigma) >= {"K", "dist", "R", "t"} and 0 < sigma["K"][0][0] < 1.0


@pytest.fixture(scope="module")
def large_plate_views():
    """Noise-free 2448x2048 renders of 15 partial views per camera: the 1920x1200 pair's angles of view,
    the plate 1.2x the field of view (50-70 % of its dots in each view)."""
    w, h = 2448, 2048
    f = 3500.0 * w / 1920
    aim = np.array([0.0, 0.0, 450.0])
    cams = []
    for x, df, dist in ((-100.0, 0.0, [-0.08, 0.12, 0.0003, -0.0002, 0]),
                        (100.0, 0.015, [-0.06, 0.08, -0.0002, 0.0003, 0])):
        R, t = look_at([x, 0.0, 0.0], aim, up=(0, -1, 0))
        K = [[f * (1 + df), 0, w / 2 - 3 + 8 * df * 100], [0, f * (1 + df), h / 2 + 4], [0, 0, 1]]
        cams.append(Camera(K=K, dist=dist, R=R, t=t, image_size=(w, h)))
    rows = int(round(8 * (h / w) / (1200 / 1920)))
    pattern = markerdot_pattern(SPEC, (-12, 12, -rows, rows), dot_mm=5.0)
    poses = plate_poses(np.array([c.center for c in cams]), aim, 15, np.random.default_rng(2))
    return cams, [render_plane_views(c, poses, pattern, dark=DARK, bright=BRIGHT) for c in cams]


@pytest.mark.slow  # about 10 minutes of rendering and calibration: `make test-all`, not CI
@pytest.mark.parametrize("white_on_black", [False, True])
def test_stereo_floors_at_2448x2048_with_15_views(large_plate_views, white_on_black):
    cams, renders = large_plate_views
    left, right = _photos(renders, white_on_black, 21 + white_on_black)
    rig, report = calibrate_stereo(SPEC, left, right)
    assert report.rms_px <= 0.1 and len(report.view_names) == 15
    for est, true in zip(rig.cameras.values(), cams):
        assert np.abs(np.diag(est.K)[:2] / np.diag(true.K)[:2] - 1).max() < 0.001
        assert np.linalg.norm(est.K[:2, 2] - true.K[:2, 2]) < 2.0
    R_rel = cams[1].R @ cams[0].R.T
    t_rel = cams[1].t - R_rel @ cams[0].t
    right_est = rig.cameras["right"]
    assert abs(np.linalg.norm(right_est.t) / np.linalg.norm(t_rel) - 1) < 0.001
    assert np.degrees(np.arccos(np.clip((np.trace(right_est.R.T @ R_rel) - 1) / 2, -1, 1))) < 0.02


def test_plate_without_a_marker_says_what_was_found():
    cams, aim = _pair(0.5)  # one half-size view is enough to lose a marker
    R, t = plate_poses(np.array([c.center for c in cams]), aim, 1, np.random.default_rng(2))[0]
    render = render_plane_views(cams[0], [(R, t)], markerdot_pattern(SPEC, EXTENT, dot_mm=5.0), dark=DARK, bright=BRIGHT)
    img = _photos([render], False, 3)[0][0].copy()
    uv = cams[0].project(np.array([[40.0, 0, 0]]) @ R.T + t)[0]  # the +x marker, painted over
    cv2.circle(img, (int(uv[0]), int(uv[1])), 20, int(np.median(img)), -1)
    with pytest.raises(BoardNotFound, match=r"found \d+ dots, 2 of 3 markers"):
        find_board(SPEC, img)


def test_a_view_says_how_many_dots_it_left_unlabelled():
    """Stray dots between the lattice's (half a pitch off it on both axes) make their neighbours
    incoherent: those dots are found but left out of the labelling, and the detection counts them."""
    cam = Camera(K=[[1400, 0, 319.5], [0, 1400, 239.5], [0, 0, 1]], image_size=(640, 480))
    R = cv2.Rodrigues(np.radians([10.0, -8.0, 5.0]))[0]
    render = render_plane_views(cam, [(R, np.array([-30.0, -20.0, 400.0]))],
                                markerdot_pattern(SPEC, (-6, 10, -5, 8), dot_mm=5.0), dark=DARK, bright=BRIGHT)
    img = photograph(render[0], np.random.default_rng(0))
    clean = find_board(SPEC, img)
    assert clean.dropped == 0 and len(clean.ids) > 150
    at = dict(zip(map(tuple, np.round(target_points(SPEC, clean.ids)[:, :2] / 10).astype(int)), clean.image_points))
    strays = [(at[(i, j)] + at[(i + 1, j + 1)]) / 2 for i, j in ((2, 2), (-3, -2), (6, 5))]
    for x, y in strays:
        cv2.circle(img, (int(round(x)), int(round(y))), 6, DARK, -1)
    det = find_board(SPEC, img)
    assert det.dropped == len(find_dots(img).areas) - 3 - len(det.ids)
    assert det.dropped >= 3 * 5  # each stray and the dots about it (48 of them here)
    assert len(det.ids) + det.dropped == len(clean.ids) + 3
    # The strays themselves are among the dots left out: no labelled dot lies where one was painted.
    gaps = np.linalg.norm(det.image_points[:, None] - np.array(strays)[None], axis=2).min(axis=0)
    assert (gaps > 3.0).all(), gaps


def test_the_calibration_report_names_each_view_that_left_dots_unlabelled():
    """Exact detections (every dot where the cameras put it) also keep every view: their RMS is rounding."""
    cams, aim = _pair()
    poses = plate_poses(np.array([c.center for c in cams]), aim, 5, np.random.default_rng(2))
    j, i = np.mgrid[EXTENT[2]:EXTENT[3] + 1, EXTENT[0]:EXTENT[1] + 1]
    ij = np.column_stack([i.ravel(), j.ravel()])
    X = target_points(SPEC, grid_ids(ij))
    dets, files = {}, {}
    for name, cam in zip(("left", "right"), cams):
        dets[name], files[name] = [], [f"{name[0].upper()}_{k}.png" for k in range(len(poses))]
        for k, (R, t) in enumerate(poses):
            uv = cam.project(X @ R.T + t)
            seen = np.all((uv > 5) & (uv < np.array(cam.image_size) - 5), axis=1)
            dets[name].append(Detection(grid_ids(ij[seen]), uv[seen], dropped=7 * k if name == "right" else 0))
    _, report = calibrate_detections(SPEC, dets, {c: cam.image_size for c, cam in zip(dets, cams)}, files)
    assert not report.rejected and len(report.view_names) == 5 and report.rms_px < 1e-6
    found = {f"R_{k}.png": len(dets["right"][k].ids) + 7 * k for k in range(1, 5)}
    assert report.dropped == {name: (7 * k, found[name]) for k, name in enumerate(found, start=1)}
    line = next(line for line in report.lines() if line.startswith("dots found but left unlabelled"))
    assert "R_0.png" not in line and "L_" not in line and f"R_4.png 28 of {found['R_4.png']}" in line


@pytest.mark.slow  # minutes of rendering (the 1920x1200 views): `make test-all`, not CI
def test_cli_stereo_names_the_right_file_and_writes_views_used(plate_views, tmp_path, capsys, caplog):
    _, _, renders = plate_views
    left, right = _photos(renders, False, 5)
    for k, (a, b) in enumerate(zip(left, right)):
        cv2.imwrite(str(tmp_path / f"L_{k}.png"), a)
        cv2.imwrite(str(tmp_path / f"R_{k}.png"), np.full_like(b, 128) if k == 4 else b)
    out = tmp_path / "calibration.json"
    code, stdout, err = _run(["calibrate", "stereo", "--board", "markerdots:10:4:3", "--left", str(tmp_path / "L_*.png"),
                              "--right", str(tmp_path / "R_*.png"), "-o", str(out), "--debug-dir", str(tmp_path / "dbg")],
                             capsys)
    assert code == 0, err
    warned = caplog.text
    assert "R_4.png: board not found" in warned and "L_4.png" not in warned and "found 0 dots, 0 of 3 markers" in warned
    data = json.loads(out.read_text())
    assert data["views_used"] == ["L_0.png", "L_1.png", "L_2.png", "L_3.png", "L_4.png"]
    assert set(data["sigma"]) == {"left", "right"} and len(data["sigma"]["right"]["dist"]) == 5
    assert (tmp_path / "dbg" / "left_L_0.png").is_file()


def test_cli_rig_where_no_view_works_is_one_short_error(tmp_path, capsys):
    for cam in ("a", "b", "c"):
        for k in range(6):
            cv2.imwrite(str(tmp_path / f"{cam}_{k}.png"), np.full((120, 160), 200, np.uint8))
    out = tmp_path / "calibration.json"
    code, _, err = _run(["calibrate", "rig", "--board", "markerdots:10:4:3", "--image", f"a={tmp_path / 'a_*.png'}",
                         "--image", f"b={tmp_path / 'b_*.png'}", "--image", f"c={tmp_path / 'c_*.png'}", "-o", str(out)],
                        capsys)
    assert code != 0 and not out.exists()
    lines = err.strip().splitlines()
    assert len(lines) <= 3 and "Traceback" not in err
    assert "only 0 usable views of 6" in err and "a_0.png" in err and "0 of 3 markers" in err


#: The 15 mm plate for the tyre rig's field: 7.5 mm dots, 31 x 25 dots (larger than the field).
WIDE_SPEC = parse_board("markerdots:15:4:3")


@pytest.fixture(scope="module")
def fisheye_plate_views():
    """The tyre paper's 90-degree fisheye (the rig's second camera), a plate lying on the contact patch:
    at the patch's centre and 72 mm off it, reaching the image's corner (2x supersampled, photographed)."""
    from pcstrain.synth.boards import look_at_pose
    from pcstrain.synth.tyre import paper_rig

    rig, R0, t0 = paper_rig("fisheye")
    cams = list(rig.cameras.values())
    middle = np.mean([c.center for c in cams], axis=0)
    poses = [look_at_pose(middle, R0 @ np.array([x, y, 0.0]) + t0, (5, -5), 17.0, np.zeros(2))
             for x, y in ((0.0, 0.0), (60.0, 40.0))]
    pattern = markerdot_pattern(WIDE_SPEC, (-15, 15, -12, 12), dot_mm=7.5)
    rng = np.random.default_rng(1)
    return cams[1], poses, [photograph(r, rng) for r in render_plane_views(cams[1], poses, pattern)]


def test_fisheye_plate_views_show_all_three_markers(fisheye_plate_views):
    # Through the fisheye and the oblique view, dot areas span 20x across one image: a global area
    # tolerance (3x about the median dot) dropped the large markers near the lens's centre.
    cam, poses, images = fisheye_plate_views
    markers = np.array([[0.0, 0, 0], [60, 0, 0], [0, 45, 0]])
    for (R, t), img in zip(poses, images):
        blobs = find_dots(img)
        uv = cam.project(markers @ R.T + t)
        dist = np.linalg.norm(blobs.centres[blobs.is_marker][:, None] - uv[None], axis=2)
        assert blobs.is_marker.sum() == 3 and dist.min(axis=0).max() < 1.0


# Near the image's corner a lattice grown with inherited cross-axis vectors once took a squeezed
# diagonal for a grid axis and labelled a patch of dots sheared by 2-3 steps.
@pytest.mark.parametrize("view", [0, 1])
def test_fisheye_plate_view_is_labelled_and_subpixel(fisheye_plate_views, view):
    cam, poses, images = fisheye_plate_views
    (R, t), img = poses[view], images[view]
    w, h = cam.image_size
    det = find_board(WIDE_SPEC, img)
    X = target_points(WIDE_SPEC, det.ids)
    pos = lambda a, b: np.column_stack([a, b, np.zeros_like(a)]) @ R.T + t  # noqa: E731
    true = cam.project(X @ R.T + t) + projected_disc_bias(cam, pos, X[:, :2], np.full(len(X), 7.5))
    err = np.linalg.norm(det.image_points - true, axis=1)
    assert err.max() < 0.3  # every label right: a wrong one is a pitch (> 15 px) off
    assert np.sqrt(np.mean(err ** 2)) < 0.06
    # The dots wholly inside the image (20 px from its edge) are all found, but for the markers and 2 %.
    j, i = np.mgrid[-15:16, -12:13]
    uv = cam.project(np.column_stack([j.ravel(), i.ravel(), np.zeros(i.size)]) * 15.0 @ R.T + t)
    inside = np.all((uv > 20) & (uv < [w - 20, h - 20]), axis=1)
    assert len(det.ids) >= 0.98 * inside.sum() - 3
