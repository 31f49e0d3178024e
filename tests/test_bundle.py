"""N-camera bundle adjustment: a 4-camera rig around a cylinder, and sigmas against the scatter of noise draws."""
import numpy as np
import pytest

from pcstrain.camera.boards import Detection, calibrate_detections, calibrate_rig, grid_ids, parse_board, target_points
from pcstrain.camera.model import Camera
from pcstrain.camera.rig import epipolar_distances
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


def test_view_poses_eliminated_block_by_block_give_the_dense_solution_and_covariance():
    """The normal equations solved through the Schur complement of the 6 x 6 view-pose blocks agree
    with the dense solve, and the inverted complement is the rig block of the inverse."""
    from pcstrain.camera.bundle import Observations, _Problem, _schur, _solve_normal

    rng = np.random.default_rng(4)
    nc, nv, per = 3, 5, 30
    cam, view = np.divmod(np.arange(nc * nv * per) // per, nv)
    obs = Observations(cam, view, rng.normal(size=(len(cam), 3)), rng.normal(size=(len(cam), 2)))
    prob = _Problem(obs, nc, np.arange(nv), np.ones(9 * nc + 6 * (nc - 1) + 6 * nv, bool))
    pattern = prob.sparsity()
    J = pattern.tocsr().multiply(rng.normal(size=pattern.shape)).toarray()
    A, g = J.T @ J, J.T @ rng.normal(size=len(J))
    n_rig = 9 * nc + 6 * (nc - 1)
    assert np.allclose(_solve_normal(A, g, n_rig), np.linalg.solve(A, -g), rtol=1e-8, atol=1e-10)
    assert np.allclose(np.linalg.inv(_schur(A, n_rig)[0]), np.linalg.inv(A)[:n_rig, :n_rig], rtol=1e-6, atol=1e-12)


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
    # Epipolar distances per pair and view: the dropped image takes no part in cam2's pairs.
    assert {"cam0-cam1", "cam2-cam3"} <= set(report.epipolar)
    assert "cam0_5.png" in report.epipolar["cam0-cam1"] and "cam0_5.png" not in report.epipolar["cam2-cam3"]
    d = np.concatenate(list(report.epipolar["cam2-cam3"].values()))
    assert 0.01 < np.sqrt(np.mean(d ** 2)) < 0.06  # 0.03 px of noise in both images
    assert any(line.startswith("epipolar error cam0-cam1: RMS") for line in report.lines())
    assert set(report.seconds) == {"initial estimates", "bundle adjustment"}
    assert all(wall > 0 and cpu >= 0 for wall, cpu in report.seconds.values())


def test_epipolar_distance_is_the_offset_across_the_line():
    a, b = _ring_rig()[:2]
    b = Camera(K=b.K, dist=np.zeros(5), R=b.R, t=b.t, image_size=b.image_size)
    rng = np.random.default_rng(4)
    X = rng.uniform(-40, 40, (50, 3))
    uv_a, uv_b = a.project(X), b.project(X)
    assert np.abs(epipolar_distances(a, b, uv_a, uv_b)).max() < 1e-6
    # The epipolar line of X's image in a: camera b's image of two points on a's ray through X.
    centre = a.center
    p1, p2 = b.project(centre + 0.9 * (X - centre)), b.project(centre + 1.1 * (X - centre))
    along = (p2 - p1) / np.linalg.norm(p2 - p1, axis=1, keepdims=True)
    normal = np.column_stack([-along[:, 1], along[:, 0]])
    shift = rng.uniform(0.1, 3.0, 50)
    d = epipolar_distances(a, b, uv_a, uv_b + shift[:, None] * normal + 5 * along)
    assert np.allclose(d, shift, atol=1e-6)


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


def _scaled_ring(scale: float) -> list[Camera]:
    """The ring rig at ``scale`` times 1920x1200, focal lengths and principal points scaled alike."""
    return [Camera(K=np.array(c.K) * [[scale, 1, scale], [1, scale, scale], [1, 1, 1]], dist=c.dist, R=c.R, t=c.t,
                   image_size=(round(SIZE[0] * scale), round(SIZE[1] * scale))) for c in _ring_rig()]


#: A double-sided marker-dot plate, 25 x 17 dots of 5 mm: 50-70 % of it in view of each camera.
PLATE = dict(extent=(-12, 12, -8, 8), dot_mm=5.0)


def _rendered_ring(scale: float, n_views: int, seed: int = 7):
    """Each ring camera's photographs of the plate: lighting gradient, blur 0.8 px, noise, JPEG 90."""
    from pcstrain.synth.boards import markerdot_pattern, photograph, render_plane_views

    cams = _scaled_ring(scale)
    _, _, poses = _views(cams, n=n_views)
    pattern = markerdot_pattern(SPEC, **PLATE)
    rng = np.random.default_rng(seed)
    images = {f"cam{k}": [photograph(r, rng) for r in render_plane_views(c, poses, pattern)] for k, c in enumerate(cams)}
    return cams, poses, images


@pytest.fixture(scope="module")
def rendered_ring():
    return _rendered_ring(1.0, 12)


@pytest.mark.slow
def test_four_camera_ring_from_rendered_images(rendered_ring):
    """One bundle adjustment of the ring from rendered photographs: centres within 0.05 mm at 300 mm;
    the predicted sigmas within a factor 1.5 of the scatter over 10 noise draws added to the detected dots."""
    cams, poses, images = rendered_ring
    rig, report = calibrate_rig(SPEC, images)
    truth = _in_reference(cams)
    assert not report.skipped and not report.rejected and report.rms_px < 0.1
    assert max(np.linalg.norm(e.center - t.center) for e, t in zip(rig.cameras.values(), truth)) < 0.05
    from pcstrain.camera.boards import find_board

    dets = {c: [find_board(SPEC, im) for im in ims] for c, ims in images.items()}
    files = {c: [f"{c}_{k}.png" for k in range(len(poses))] for c in dets}
    runs = []
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        noisy = {c: [Detection(d.ids, d.image_points + rng.normal(0, 0.05, d.image_points.shape), d.areas) for d in ds]
                 for c, ds in dets.items()}
        runs.append(calibrate_detections(SPEC, noisy, {c: cams[0].image_size for c in dets}, files)[0])
    centres = np.array([[cam.center for cam in r.cameras.values()] for r in runs])
    sig_c = np.array([[s["center"] for s in r.extra["sigma"].values()] for r in runs]).mean(axis=0)
    ratio = np.sqrt(np.mean(centres.std(axis=0, ddof=1)[1:] ** 2 / sig_c[1:] ** 2))
    assert 1 / 1.5 < ratio < 1.5, ratio


@pytest.mark.parametrize("white_on_black", [False, True])
def test_both_faces_of_the_plate_are_labelled(white_on_black):
    """The rear pair sees the plate from behind (mirrored): every dot still gets its own grid label,
    in either polarity (CI guard of the rendered ring above: one half-size view, front and rear)."""
    from pcstrain.camera.boards import find_board
    from pcstrain.camera.sheet import projected_disc_bias
    from pcstrain.synth.boards import markerdot_pattern, photograph, render_plane_views

    cams = _scaled_ring(0.5)
    R, t = _views(cams, n=1)[2][0]
    pattern = markerdot_pattern(SPEC, **PLATE, white_on_black=white_on_black)
    rng = np.random.default_rng(3)
    for c in (cams[0], cams[2]):
        det = find_board(SPEC, photograph(render_plane_views(c, [(R, t)], pattern)[0], rng))
        X = target_points(SPEC, det.ids)
        pos = lambda a, b: np.column_stack([a, b, np.zeros_like(a)]) @ R.T + t  # noqa: E731
        true = c.project(X @ R.T + t) + projected_disc_bias(c, pos, X[:, :2], np.full(len(X), 5.0))
        err = np.linalg.norm(det.image_points - true, axis=1)
        assert len(det.ids) > 150 and err.max() < 0.3  # a wrong label is a pitch (~40 px) off
