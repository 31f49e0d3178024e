"""Wide-angle lens models (rational with thin prism, fisheye): projection, back-projection,
calibration.json, imports and board calibration through a 90-degree lens."""
import json

import cv2
import numpy as np
import pytest

from pcstrain.camera.boards import BORDER_SIGMA_PX
from pcstrain.camera.model import Camera
from pcstrain.errors import InputError
from pcstrain.camera.rig import Rig
from pcstrain.io.calibration import load_rig, rig_from_dict, rig_to_dict, save_rig
from pcstrain.synth.rigs import WIDE_LENSES, wide_angle_camera, wide_angle_stereo_rig

#: Board-corner noise (px): what sub-pixel detection leaves on rendered boards through a 90-degree lens.
NOISE = 0.02
#: ... and what it leaves on boards rendered closer to a sensor's integration (6x supersampled).
SUBPIXEL = 0.01
POSE = dict(R=cv2.Rodrigues(np.array([0.1, -0.25, 0.05]))[0], t=[10.0, -5.0, 200.0])


def _field_points(cam: Camera, rng, n: int = 4000) -> np.ndarray:
    """World points seen anywhere in ``cam``'s image, corners included, 150-400 mm away."""
    w, h = cam.image_size
    uv = np.vstack([rng.uniform([0, 0], [w - 1, h - 1], (n, 2)), [[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]]])
    o, d = cam.rays(uv)
    return o + d * rng.uniform(150, 400, (len(uv), 1))


def test_rational_projection_matches_opencv(rng):
    cam = wide_angle_camera("rational", **POSE)
    X = _field_points(cam, rng)
    cv_uv = cv2.projectPoints(X, cv2.Rodrigues(cam.R)[0], cam.t, cam.K, cam.dist)[0].reshape(-1, 2)
    assert np.max(np.abs(cam.project(X) - cv_uv)) < 1e-9


def test_fisheye_projection_matches_opencv(rng):
    cam = wide_angle_camera("fisheye", **POSE)
    X = _field_points(cam, rng)
    cv_uv = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), cv2.Rodrigues(cam.R)[0], cam.t, cam.K,
                                      cam.dist)[0].reshape(-1, 2)
    assert np.max(np.abs(cam.project(X) - cv_uv)) < 1e-9


@pytest.mark.parametrize("model", ["rational", "fisheye"])
def test_wide_lens_back_projection_round_trip_to_the_corners(model, rng):
    cam = wide_angle_camera(model, **POSE)
    w, h = cam.image_size
    uv = np.vstack([rng.uniform([0, 0], [w - 1, h - 1], (20000, 2)), [[0, 0], [w - 1, h - 1]]])
    origin, d = cam.rays(uv)
    assert np.all(np.isfinite(d))
    X = origin + d * rng.uniform(100, 600, (len(uv), 1))
    assert np.max(np.abs(cam.project(X) - uv)) < 1e-6
    # A 90-degree lens with about 10 % barrel distortion at the corners (the tyre paper's kind).
    corner = cam.pixels_to_normalized(np.array([[w - 1.0, h - 1.0]]))[0]
    pinhole = np.linalg.solve(cam.K, [w - 1.0, h - 1.0, 1.0])[:2]
    assert 0.08 < 1 - np.linalg.norm(pinhole) / np.linalg.norm(corner) < 0.12
    assert 2 * np.degrees(np.arctan(np.linalg.norm(cam.pixels_to_normalized(np.array([[0.0, cam.K[1, 2]]]))))) > 84


def test_beyond_a_fold_of_the_model_nothing_is_imaged():
    # Brown k1 < 0 alone folds at r^2 = -1 / (3 k1): past it a point would image nearer the centre.
    cam = Camera(K=np.diag([500.0, 500.0, 1.0]), dist=[-0.2, 0, 0, 0, 0])
    uv = cam.project(np.array([[0.5, 0.0, 1.0], [2.0, 0.0, 1.0]]))
    assert np.all(np.isfinite(uv[0])) and np.all(np.isnan(uv[1]))


def test_calibration_json_round_trip_names_the_model(tmp_path):
    rig = wide_angle_stereo_rig("rational")
    rig.cameras["right"] = wide_angle_camera("fisheye", R=rig.cameras["right"].R, t=rig.cameras["right"].t)
    save_rig(rig, tmp_path / "c.json")
    data = json.loads((tmp_path / "c.json").read_text())
    assert data["cameras"]["left"]["model"] == "rational" and len(data["cameras"]["left"]["dist"]) == 12
    assert data["cameras"]["right"]["model"] == "fisheye" and len(data["cameras"]["right"]["dist"]) == 4
    back = load_rig(tmp_path / "c.json")
    for name in rig.cameras:
        assert back.cameras[name].model == rig.cameras[name].model
        assert np.array_equal(back.cameras[name].dist, rig.cameras[name].dist)
    # Absent model = standard, and a standard rig is written without the key (older readers keep working).
    std = rig_to_dict(rig_from_dict({"cameras": {"c": {k: v for k, v in data["cameras"]["left"].items()
                                                       if k != "model"} | {"dist": [0.1, 0, 0, 0, 0]}}}))
    assert "model" not in std["cameras"]["c"]


@pytest.mark.parametrize("model, dist, message", [
    ("wide", [0, 0, 0, 0, 0], "model must be one of"),
    ("fisheye", [0.1, 0, 0, 0, 0], "4 coefficients of the fisheye"),
    ("rational", [0.0] * 13, "12 coefficients of the rational"),
    ("standard", [0.0] * 8, "5 coefficients of the standard"),
])
def test_bad_model_or_coefficient_count_is_one_line_naming_the_key(model, dist, message):
    cam = {"K": [[700, 0, 640], [0, 700, 512], [0, 0, 1]], "dist": dist, "R": np.eye(3).tolist(),
           "t": [0, 0, 0], "image_size": [1280, 1024], "model": model}
    with pytest.raises(InputError, match=message) as err:
        rig_from_dict({"cameras": {"left": cam}}, "cal.json")
    assert "cameras.left" in str(err.value) and "\n" not in str(err.value)


def test_opencv_file_with_rational_coefficients_imports_as_rational(tmp_path):
    from pcstrain.io.imports import import_calibration

    rig = wide_angle_stereo_rig("rational")
    left, right = rig.cameras["left"], rig.cameras["right"]
    fs = cv2.FileStorage(str(tmp_path / "stereo.yml"), cv2.FILE_STORAGE_WRITE)
    for key, val in (("M1", left.K), ("D1", np.append(left.dist, [0.0, 0.0])), ("M2", right.K),
                     ("D2", np.append(right.dist, [0.0, 0.0])), ("R", right.R), ("T", right.t.reshape(3, 1))):
        fs.write(key, np.asarray(val, float))
    fs.write("imageSize", np.array([[1280, 1024]], float))
    fs.release()
    got = import_calibration(tmp_path / "stereo.yml")
    assert got.cameras["left"].model == "rational"
    assert np.allclose(got.cameras["right"].dist, WIDE_LENSES["rational"])


def _paper_rig_board_views(lens: str, repeats: int):
    """The tyre paper's rig with 90-degree lenses and its board detections at NOISE px: the precision
    chessboards rendered 2x supersampled through this lens detect to (about 0.02 / 0.01 px rms in x / y,
    test_rendered_corners_through_a_90_degree_lens)."""
    from pcstrain.synth.tyre import paper_board_detections, paper_rig

    rig, R0, t0 = paper_rig(lens)
    spec, _, dets = paper_board_detections(rig, R0, t0, NOISE, repeats)
    return rig, R0, t0, spec, dets


def _liner_error(rig, R0, t0, est) -> np.ndarray:
    """Triangulation error (mm) through ``est`` of exact pixels of the liner near the patch, round and
    deflected 20 mm, wherever both cameras see it (the common field's corners included)."""
    from pcstrain.stereo.triangulate import triangulate

    w, h = rig.reference.image_size
    a, b = np.meshgrid(np.linspace(-200, 200, 81), np.linspace(-150, 150, 61))
    X = np.vstack([(np.column_stack([a.ravel(), b.ravel(), np.full(a.size, z)])) @ R0.T + t0 for z in (0.0, 20.0)])
    uv = [c.project(X) for c in rig.cameras.values()]
    both = np.all([np.all((q >= 0) & (q <= [w - 1, h - 1]), axis=1) for q in uv], axis=0)
    assert both.sum() > 5000
    Xe, _ = triangulate(est, [q[both] for q in uv])
    return np.linalg.norm(Xe - X[both], axis=1)


def _opencv_fisheye_stereo(spec, dets, size) -> Rig:
    """The reference fit: OpenCV's fisheye calibration of each camera alone (all its views), then its
    stereo calibration on the shared views with those intrinsics held."""
    from pcstrain.camera.boards import target_points

    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    o = lambda d: target_points(spec, d.ids).reshape(-1, 1, 3)  # noqa: E731
    p = lambda d: d.image_points.reshape(-1, 1, 2)  # noqa: E731
    intr = [cv2.fisheye.calibrate([o(d) for d in ds if d], [p(d) for d in ds if d], size, None, None, flags=flags,
                                  criteria=crit)[1:3] for ds in dets.values()]
    left, right = dets.values()
    both = [(a, b) for a, b in zip(left, right) if a and b]
    out = cv2.fisheye.stereoCalibrate([o(a) for a, _ in both], [p(a) for a, _ in both], [p(b) for _, b in both],
                                      *intr[0], *intr[1], size, flags=flags | cv2.fisheye.CALIB_FIX_INTRINSIC,
                                      criteria=crit)
    R, T = np.asarray(out[5], float), np.ravel(out[6])
    return Rig({"left": Camera(K=intr[0][0], dist=np.ravel(intr[0][1]), image_size=size, model="fisheye"),
                "right": Camera(K=intr[1][0], dist=np.ravel(intr[1][1]), R=R, t=T, image_size=size, model="fisheye")})


def _bundle(spec, dets, size, lens):
    from pcstrain.camera.boards import calibrate_detections

    files = {n: [f"{n}_{k}.png" for k in range(len(ds))] for n, ds in dets.items()}
    return calibrate_detections(spec, dets, {n: size for n in dets}, files, lens=lens)


def test_90_degree_lens_calibrates_through_the_bundle_better_than_opencv():
    """One calibration path for every lens model: the bundle adjustment fits the fisheye model of
    both cameras with their relative pose (59 views), reprojects within 0.1 px, reports sigmas of
    every coefficient, and triangulates the whole common field at least as well as OpenCV's
    fisheye stereo calibration of the same views (measured 0.011 against 0.022 mm rms)."""
    rig, R0, t0, spec, dets = _paper_rig_board_views("fisheye", repeats=1)
    size = rig.reference.image_size
    est, report = _bundle(spec, dets, size, "fisheye")
    assert report.rms_px <= 0.1 and not report.rejected
    assert all(c.model == "fisheye" for c in est.cameras.values())
    sigma = est.extra["sigma"]["right"]
    assert len(sigma["dist"]) == 4 and all(0 < s < 0.01 for s in sigma["dist"]) and max(sigma["center"]) > 0
    assert "left-right" in report.epipolar
    # Views spanning the field pin the lens down to its border: no warning (0.07 px measured).
    assert max(est.extra["border_sigma_px"].values()) < BORDER_SIGMA_PX
    err = _liner_error(rig, R0, t0, est)
    ref = _liner_error(rig, R0, t0, _opencv_fisheye_stereo(spec, dets, size))
    rms, ref_rms = np.sqrt(np.mean(err ** 2)), np.sqrt(np.mean(ref ** 2))
    print(f"bundle {rms:.4f} mm rms, max {err.max():.4f}; OpenCV {ref_rms:.4f} mm rms, max {ref.max():.4f}")
    assert rms <= ref_rms and err.max() <= ref.max()
    assert rms <= 0.012 and err.max() <= 0.015


def test_a_lens_the_boards_leave_free_at_the_border_is_warned_about(caplog):
    """Ten 11 x 8 board views all within the middle fifth of a 90-degree fisheye's image (exact corners
    plus 0.02 px noise) reproject at noise level, but leave the distortion free at the border (27 px
    sigma measured there): the calibration says so instead of passing it silently."""
    from pcstrain.camera.boards import Detection, calibrate_detections, object_points, parse_board
    from pcstrain.synth.rigs import field_board_poses

    spec = parse_board("chessboard:11:8:12")
    obj = object_points(spec)
    cam = wide_angle_camera("fisheye")
    rng = np.random.default_rng(0)
    poses = field_board_poses(Rig({"c": cam}), spec, distance=250.0, reach=0.2, grid=(3, 3))
    dets = {"c": [Detection(np.arange(len(obj)), cam.project(obj @ R.T + t) + rng.normal(0, 0.02, (len(obj), 2)))
                  for R, t in poses]}
    with caplog.at_level("WARNING", logger="pcstrain.camera.boards"):
        est, report = calibrate_detections(spec, dets, {"c": cam.image_size}, {"c": [f"v{k}" for k in range(10)]},
                                           lens="fisheye")
    assert report.rms_px < 0.05 and est.extra["border_sigma_px"]["c"] > 10 * BORDER_SIGMA_PX
    assert any("camera c: the fisheye lens model is uncertain" in r.message for r in caplog.records)


@pytest.mark.slow
def test_rendered_corners_through_a_90_degree_lens():
    """The corner precision behind the calibration tests' noise: 11 x 8 chessboards rendered through
    the 90-degree fisheye lens (4 views of the left camera spanning its field, 0.5 grey-level noise,
    8-bit), detected and refined as ``calibrate`` does, against the exact projections. Rendered 2x
    supersampled the edges alias and the corners are off by about 0.02 / 0.01 px rms (x / y, up to
    0.11 px, the same without noise); 6x supersampled, closer to a sensor's integration over each
    pixel, by 0.0078 / 0.0051 px (max 0.048)."""
    from pcstrain.camera.boards import find_board, target_points
    from pcstrain.synth.rigs import field_board_views
    from pcstrain.synth.tyre import paper_board_detections, paper_rig

    rig, R0, t0 = paper_rig("fisheye")
    spec, poses, _ = paper_board_detections(rig, R0, t0, 0.0)
    cam = rig.reference
    own = [(R, t) for R, t, who in poses if who == [0]][:4]
    images, = field_board_views(Rig({"left": cam}), spec, own, noise=0.5, supersample=6)
    err = np.vstack([find_board(spec, img).image_points - cam.project(target_points(spec, np.arange(88)) @ R.T + t)
                     for img, (R, t) in zip(images, own)])
    rms = np.sqrt(np.mean(err ** 2, axis=0))
    print(f"corner error rms x {rms[0]:.4f} y {rms[1]:.4f} px, bias {err.mean(axis=0)}, max {np.abs(err).max():.4f}")
    assert np.all(rms <= SUBPIXEL) and np.all(np.abs(err.mean(axis=0)) <= 0.005)


@pytest.mark.slow
def test_90_degree_lens_triangulates_within_0_01_mm_across_the_field():
    """Issue item: triangulation within 0.01 mm across the whole common field, corners included,
    reprojection RMS <= 0.1 px. Corners at SUBPIXEL noise (what rendered corners through the lens
    measure, above) and four times the views of the fast test (about 230): the calibration's scatter
    falls as 1 / sqrt(views) (benchmarks/bench_lens_budget.py)."""
    from pcstrain.synth.tyre import paper_board_detections, paper_rig

    rig, R0, t0 = paper_rig("fisheye")
    spec, _, dets = paper_board_detections(rig, R0, t0, SUBPIXEL, repeats=4)
    est, report = _bundle(spec, dets, rig.reference.image_size, "fisheye")
    assert report.rms_px <= 0.1
    err = _liner_error(rig, R0, t0, est)
    print(f"triangulation rms {np.sqrt(np.mean(err ** 2)):.4f} mm, max {err.max():.4f} mm")
    assert err.max() <= 0.01


def _rendered_end_to_end(supersample: int, lens: str = "fisheye"):
    """The 59 board views of the bundle test above rendered (not projected) through the paper rig's
    fisheye lenses, 0.5 grey-level noise, 8-bit; detected, calibrated by the bundle as ``lens``. Returns the report,
    the calibrated rig, the corner errors against the exact projections and the liner's error (mm)."""
    from pcstrain.camera.boards import detect
    from pcstrain.synth.tyre import paper_board_detections, paper_board_images, paper_rig

    rig, R0, t0 = paper_rig("fisheye")
    spec, poses, exact = paper_board_detections(rig, R0, t0, 0.0)
    images = paper_board_images(rig, spec, poses, supersample=supersample, noise=0.5)
    dets = {n: [None if img is None else detect(spec, img) for img in imgs] for n, imgs in images.items()}
    corner = np.vstack([d.image_points - exact[n][v].image_points[d.ids] for n, ds in dets.items()
                        for v, d in enumerate(ds) if d is not None])
    est, report = _bundle(spec, dets, rig.reference.image_size, lens)
    return report, est, corner, _liner_error(rig, R0, t0, est)


@pytest.mark.slow
def test_rendered_boards_through_a_90_degree_lens_triangulate_within_0_01_mm():
    """Issue item end to end: the paper's rig (1280 x 1024, 90-degree fisheye, 10.6 % barrel at the
    corners), 59 board views rendered 6x supersampled with 0.5 grey-level noise, detected, calibrated by
    the bundle: reprojection RMS <= 0.1 px, triangulation of the liner within 0.01 mm over the whole
    common field, corners included."""
    report, _, corner, err = _rendered_end_to_end(6)
    print(f"corners rms {np.sqrt(np.mean(corner ** 2)):.4f} px; fit rms {report.rms_px:.4f} px; "
          f"triangulation rms {np.sqrt(np.mean(err ** 2)):.4f} mm, max {err.max():.4f} mm")
    assert report.rms_px <= 0.1 and err.max() <= 0.01
