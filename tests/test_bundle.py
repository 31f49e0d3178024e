"""N-camera bundle adjustment: a 4-camera rig around a cylinder, and sigmas against the scatter of noise draws."""
import numpy as np
import pytest

from pcstrain.camera.boards import Detection, calibrate_detections, grid_ids, parse_board, target_points
from pcstrain.camera.model import Camera
from pcstrain.errors import InputError
from pcstrain.synth.boards import look_at_pose
from pcstrain.synth.rigs import look_at

SPEC = parse_board("markerdots:10:4:3")
SIZE = (1920, 1200)


def _ring_rig() -> list[Camera]:
    """Two stereo pairs 180 degrees apart, 300 mm from a vertical axis, all looking at it."""
    cams = []
    for k, az in enumerate((-15.0, 15.0, 165.0, 195.0)):
        a = np.radians(az)
        R, t = look_at([300 * np.cos(a), 300 * np.sin(a), 20.0 * (k % 2)], [0.0, 0.0, 0.0])
        cams.append(Camera(K=[[2500 + 20 * k, 0, 960 + 3 * k], [0, 2500 + 20 * k, 600 - 2 * k], [0, 0, 1]],
                           dist=[-0.05 - 0.01 * k, 0.08, 0.0002, -0.0001, 0], R=R, t=t, image_size=SIZE))
    return cams


def _views(cams, n=12, seed=3):
    """A double-sided plate on the axis, tilted and spun: the front pair sees its face, the rear pair its back."""
    rng = np.random.default_rng(seed)
    j, i = np.mgrid[-7:8, -10:11]
    ij = np.column_stack([i.ravel(), j.ravel()])
    X = target_points(SPEC, grid_ids(ij))
    poses = [look_at_pose(np.array([300.0, 0, 0]), rng.uniform(-15, 15, 3), tuple(rng.uniform(-35, 35, 2)),
                          rng.uniform(-180, 180), np.zeros(2)) for _ in range(n)]
    return ij, X, poses


def _detections(cams, ij, X, poses, noise, rng):
    dets = {}
    for c, cam in enumerate(cams):
        dets[f"cam{c}"] = []
        for R, t in poses:
            uv = cam.project(X @ R.T + t)
            w, h = SIZE
            seen = np.all(np.isfinite(uv), axis=1) & (uv[:, 0] > 5) & (uv[:, 0] < w - 5) & (uv[:, 1] > 5) & (uv[:, 1] < h - 5)
            dets[f"cam{c}"].append(Detection(grid_ids(ij[seen]), uv[seen] + rng.normal(0, noise, (seen.sum(), 2))))
    return dets


def _in_reference(cams):
    R0, t0 = cams[0].R, cams[0].t
    return [Camera(K=c.K, dist=c.dist, R=c.R @ R0.T, t=c.t - c.R @ R0.T @ t0, image_size=c.image_size) for c in cams]


@pytest.fixture(scope="module")
def ring():
    cams = _ring_rig()
    ij, X, poses = _views(cams)
    return cams, ij, X, poses


def _calibrate(ring, seed, noise=0.03):
    cams, ij, X, poses = ring
    dets = _detections(cams, ij, X, poses, noise, np.random.default_rng(seed))
    files = {c: [f"{c}_{k}.png" for k in range(len(poses))] for c in dets}
    return calibrate_detections(SPEC, dets, {c: SIZE for c in dets}, files)


@pytest.mark.slow
def test_four_camera_ring_centres_and_sigmas(ring):
    truth = _in_reference(ring[0])
    runs = [_calibrate(ring, seed) for seed in range(10)]
    centres = np.array([[cam.center for cam in rig.cameras.values()] for rig, _ in runs])
    fx = np.array([[cam.K[0, 0] for cam in rig.cameras.values()] for rig, _ in runs])
    true_c = np.array([c.center for c in truth])
    # Every camera's centre within 0.05 mm of the truth at 300 mm, in every draw (the rear pair
    # is placed only through the double-sided plate).
    assert np.abs(centres - true_c).max() < 0.05
    assert np.abs(fx / [c.K[0, 0] for c in truth] - 1).max() < 0.001
    # Predicted sigmas against the scatter over the 10 draws: pooled over the 9 centre coordinates
    # of the three moving cameras and over the 4 focal lengths, within a factor 1.5.
    sig_c = np.array([[s["center"] for s in rig.extra["sigma"].values()] for rig, _ in runs]).mean(axis=0)
    sig_f = np.array([[s["K"][0][0] for s in rig.extra["sigma"].values()] for rig, _ in runs]).mean(axis=0)
    ratio_c = np.sqrt(np.mean(centres.std(axis=0, ddof=1)[1:] ** 2 / sig_c[1:] ** 2))
    ratio_f = np.sqrt(np.mean(fx.std(axis=0, ddof=1) ** 2 / sig_f ** 2))
    assert 1 / 1.5 < ratio_c < 1.5, ratio_c
    assert 1 / 1.5 < ratio_f < 1.5, ratio_f
    rig, report = runs[0]
    assert list(rig.cameras) == ["cam0", "cam1", "cam2", "cam3"]
    assert np.allclose(rig.cameras["cam0"].R, np.eye(3)) and rig.extra["sigma"]["cam0"]["t"] == [0.0, 0.0, 0.0]
    assert len(rig.extra["views_used"]) == 12 and report.rms_px < 0.05


def test_outlier_view_is_named_and_dropped(ring):
    cams, ij, X, poses = ring
    dets = _detections(cams, ij, X, poses, 0.03, np.random.default_rng(0))
    bad = dets["cam2"][5]
    # A view whose pixels are stretched 1 % cannot fit the camera the other views agree on.
    dets["cam2"][5] = Detection(bad.ids, bad.image_points * [1.01, 1.0] - [9.6, 0.0])
    files = {c: [f"{c}_{k}.png" for k in range(len(poses))] for c in dets}
    rig, report = calibrate_detections(SPEC, dets, {c: SIZE for c in dets}, files)
    assert report.rejected == ["cam2_5.png"]
    assert report.rms_px < 0.05
    assert len(rig.extra["views_used"]) == 12  # the other cameras still use view 5


def test_camera_sharing_no_view_is_an_error(ring):
    cams, ij, X, poses = ring
    dets = _detections(cams, ij, X, poses, 0.05, np.random.default_rng(0))
    dets["cam3"] = dets["cam3"][:6] + [None] * 6
    for c in ("cam0", "cam1", "cam2"):
        dets[c] = [None] * 6 + dets[c][6:]
    files = {c: [f"{c}_{k}.png" for k in range(len(poses))] for c in dets}
    with pytest.raises(InputError, match="camera cam3 sees the board in no view"):
        calibrate_detections(SPEC, dets, {c: SIZE for c in dets}, files)


def test_half_turned_symmetric_grid_in_one_camera_is_relabelled():
    """A circle grid maps onto itself under a half turn, so a detector may number one camera's view
    from the opposite corner; the relative pose that agrees with the other views decides."""
    spec = parse_board("circles:8:6:15")
    cams = _ring_rig()[:2]
    rng = np.random.default_rng(5)
    X = target_points(spec, np.arange(48))
    centre = X[:, :2].mean(axis=0)
    poses = [look_at_pose(np.array([300.0, 0, 0]), rng.uniform(-10, 10, 3), tuple(rng.uniform(-30, 30, 2)),
                          rng.uniform(-20, 20), centre) for _ in range(6)]
    dets = {}
    for c, cam in enumerate(cams):
        dets[f"cam{c}"] = [Detection(np.arange(48), cam.project(X @ R.T + t) + rng.normal(0, 0.03, (48, 2)))
                           for R, t in poses]
    flipped = dets["cam1"][2]
    dets["cam1"][2] = Detection(np.arange(48)[::-1].copy(), flipped.image_points)
    files = {c: [f"{c}_{k}.png" for k in range(6)] for c in dets}
    rig, report = calibrate_detections(spec, dets, {c: SIZE for c in dets}, files)
    truth = _in_reference(cams)
    assert not report.rejected and len(report.view_names) == 6 and report.rms_px < 0.05
    # Six views of 48 dots place the camera to ~0.1 mm; a half-turned view would leave it metres off.
    assert np.linalg.norm(rig.cameras["cam1"].center - truth[1].center) < 0.3
