"""Series tracking with reference updating, PTV-DIC hybrid, preprocessing and speckle rating."""
import numpy as np
import pytest

from pcstrain.camera.model import Camera
from pcstrain.dic.engine import DICSettings, correlate
from pcstrain.dic.preprocess import local_contrast
from pcstrain.dic.ptv import DIC_ONLY, LOST, PTV_DIC, find_targets, track_targets
from pcstrain.dic.tracking import track_series
from pcstrain.dic.speckle_quality import assess_speckle
from pcstrain.errors import InputError
from pcstrain.synth.boards import dot_pattern
from pcstrain.synth.render import Plane, render
from pcstrain.synth.speckle import Speckle, render_speckle

N = 384
C = N / 2


@pytest.fixture(scope="module")
def stretched_frames():
    """A speckle stretched to 25 % in x (and -7.5 % in y) over 11 frames."""
    sp = Speckle.random(N, N, seed=3)
    steps = np.linspace(0, 0.25, 11)
    frames = [render_speckle(sp, N, N, (lambda e: lambda x, y: ((x - C) / (1 + e) + C, (y - C) / (1 - 0.3 * e) + C))(e),
                             rng=np.random.default_rng(i)).astype(float) for i, e in enumerate(steps)]
    return steps, frames


@pytest.mark.parametrize("mode", ["first", "previous"])
def test_large_stretch_tracked_and_accumulated(stretched_frames, mode):
    steps, frames = stretched_frames
    res = track_series(frames, DICSettings(step=16), reference=mode)
    assert [r.reference_frame for r in res][-1] == (0 if mode == "first" else 9)
    for r, e in zip(res, steps):
        ok = r.valid
        assert ok.sum() > 100
        assert np.nanmean(r.gradient[ok, 0, 0]) == pytest.approx(e, abs=3e-4)
        assert np.nanmean(r.gradient[ok, 1, 1]) == pytest.approx(-0.3 * e, abs=3e-4)
        truth = (r.origin[ok] - C) * [e, -0.3 * e]
        assert np.sqrt(np.mean(np.sum((r.displacement[ok] - truth) ** 2, axis=1))) < 0.02
    # Once lost, a point stays lost.
    for a, b in zip(res, res[1:]):
        assert not np.any(b.valid & ~a.valid)


def test_auto_reference_switches_when_correlation_drops(stretched_frames):
    _, frames = stretched_frames
    res = track_series(frames[:5], DICSettings(step=24), reference="auto", auto_zncc=0.99999)
    assert res[-1].reference_frame > 0
    assert np.nanmean(res[-1].gradient[:, 0, 0]) == pytest.approx(0.1, abs=3e-4)


def test_series_bad_input(stretched_frames):
    _, frames = stretched_frames
    with pytest.raises(InputError, match="frame 2: image is"):
        track_series([frames[0], frames[1], frames[2][:-8]], DICSettings(step=32))
    with pytest.raises(InputError, match="`reference`"):
        track_series(frames, reference="last")


def _dot_frames():
    cam = Camera(K=[[2000, 0, 319.5], [0, 2000, 239.5], [0, 0, 1]], image_size=(640, 480))
    j, i = np.mgrid[0:14, 0:18]
    cent = np.column_stack([i.ravel() * 3.0, j.ravel() * 3.0])
    cent -= cent.mean(axis=0)
    frames, truth = [], []
    for k, e in enumerate((0.0, 0.01, 0.03, 0.06)):
        pts = cent * [1 + e, 1 - 0.4 * e]
        t = np.array([2.0 * e, 0.0, 400.0])
        img = render(cam, Plane(np.eye(3), t), dot_pattern(pts, np.full(len(pts), 1.2), (-40, -30), (40, 30)),
                     rng=np.random.default_rng(k), noise=1.0).astype(float)
        frames.append(img)
        truth.append(cam.project(np.column_stack([pts, np.zeros(len(pts))]) + t))
    return frames, truth


def test_ptv_dic_hybrid_with_blobs_lost_in_a_wrinkle():
    frames, truth = _dot_frames()
    # A fold washes out some dots in the last frame (contrast down to 20 % at its centre,
    # smoothly): too faint to threshold, still textured enough to correlate.
    f = frames[3]
    white = np.percentile(f, 99)
    yy, xx = np.mgrid[0:f.shape[0], 0:f.shape[1]]
    contrast = 1 - 0.8 * np.exp(-((xx - 330) ** 2 + (yy - 220) ** 2) / (2 * 30.0 ** 2))
    frames[3] = white - contrast * (white - f)
    targets = find_targets(frames[0])
    assert len(targets.centroids) == 14 * 18
    res = track_targets(frames, targets)
    for k in range(4):
        d = np.linalg.norm(res[k].positions[:, None] - truth[k][None], axis=2)
        err = np.nanmin(d, axis=1)
        assert np.nanmedian(err) < 0.05 and np.nanmax(err) < 0.2
    last = res[3]
    assert np.sum(last.mode == DIC_ONLY) >= 4 and np.sum(last.mode == LOST) == 0
    assert np.sum(last.mode == PTV_DIC) > 200


def test_local_contrast_rescaling_equalises_lighting():
    """A spotlight on the current image only (gain 0.15 at the corners to 1.15 in the middle):
    plain ZNCC loses the dim corners, rescaling both images keeps every point and the shift."""
    sp = Speckle.random(256, 256, seed=4)
    ref = render_speckle(sp, 256, 256, rng=np.random.default_rng(0)).astype(float)
    u0, v0 = 0.4, -0.3
    y, x = np.mgrid[0:256, 0:256]
    spot = 0.15 + np.exp(-((x - 128) ** 2 + (y - 128) ** 2) / (2 * 30.0 ** 2))
    cur = spot * render_speckle(sp, 256, 256, lambda x, y: (x - u0, y - v0), rng=np.random.default_rng(1))
    out = local_contrast(cur, 31)
    corner, middle = out[10:60, 10:60], out[103:153, 103:153]
    assert cur[103:153, 103:153].std() > 4 * cur[10:60, 10:60].std()
    assert corner.std() == pytest.approx(middle.std(), rel=0.25)
    plain = correlate(ref, cur, DICSettings(step=16))
    assert plain.valid.mean() < 0.8
    rescaled = correlate(ref, cur, DICSettings(step=16, contrast_window=31))
    assert rescaled.valid.all()
    assert np.percentile(np.hypot(rescaled.u - u0, rescaled.v - v0), 95) < 0.04


def test_speckle_rating_orders_patterns():
    sizes, floors = [], []
    for radius in (0.7, 1.5, 3.0):
        img = render_speckle(Speckle.random(256, 256, radius=radius, seed=1), 256, 256, rng=np.random.default_rng(0))
        rep = assess_speckle(img)
        sizes.append(rep.speckle_size_px)
        floors.append(rep.noise_floor_px)
        assert rep.speckle_size_px == pytest.approx(2.5 * radius, rel=0.3)
    assert "too small" in assess_speckle(render_speckle(Speckle.random(256, 256, radius=0.7, seed=1), 256, 256)).verdict
    assert floors[0] < floors[1] < floors[2]


def test_hybrid_previous_reference_follows_a_rotation_frame_0_cannot():
    """Dots turned 36 degrees in 9-degree steps: against frame 0 the blob-guided DIC (which starts
    each blob unrotated) cannot reach the turned subsets; against the previous frame every dot
    is tracked to 0.1 px of its true place."""
    cam = Camera(K=[[2000, 0, 159.5], [0, 2000, 119.5], [0, 0, 1]], image_size=(320, 240))
    j, i = np.mgrid[0:7, 0:7]
    cent = np.column_stack([i.ravel() * 3.0, j.ravel() * 3.0])
    cent -= cent.mean(axis=0)
    frames, truth = [], []
    for k, deg in enumerate((0.0, 9.0, 18.0, 27.0, 36.0)):
        c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        pts = cent @ np.array([[c, s], [-s, c]])
        t = np.array([0.0, 0.0, 400.0])
        frames.append(render(cam, Plane(np.eye(3), t), dot_pattern(pts, np.full(len(pts), 1.2), (-20, -20), (20, 20)),
                             rng=np.random.default_rng(k), noise=1.0).astype(float))
        truth.append(cam.project(np.column_stack([pts, np.zeros(len(pts))]) + t))
    targets = find_targets(frames[0])
    assert len(targets.centroids) == 49
    order = np.argmin(np.linalg.norm(targets.centroids[:, None] - truth[0][None], axis=2), axis=1)
    err = {}
    for reference in ("first", "previous"):
        res = track_targets(frames, targets, reference=reference)
        err[reference] = np.linalg.norm(res[-1].positions - truth[-1][order], axis=1)
        for a, b in zip(res, res[1:]):  # once lost, never re-found (frame 0's subsets are all still there)
            assert not np.any((b.mode != LOST) & (a.mode == LOST))
            assert np.array_equal(np.isfinite(b.positions[:, 0]), b.mode != LOST)
    good = lambda e: np.sum(np.isfinite(e) & (np.nan_to_num(e, nan=9.0) < 0.1))  # noqa: E731
    assert good(err["previous"]) == 49
    assert good(err["first"]) < 25


@pytest.mark.parametrize("layout", [((0, 0), (1, 0), (2, 0), (0, 1), (1, 1)), ((0, 0), (1, 0), (2, 0), (1, 1), (1, 2))])
def test_five_targets_are_found_labelled_and_tracked(layout):
    """Five targets, the fewest PTV takes, in rows of 3 and 2 or in a T: all labelled and tracked through a
    2 px shift. The T's dot nearest the image centre, the middle of its stem, has no neighbour across its
    nearest one, so the labels grow from the next nearest."""
    cam = Camera(K=[[2000, 0, 99.5], [0, 2000, 79.5], [0, 0, 1]], image_size=(200, 160))
    cent = np.array(layout, float) * 3.0
    cent -= cent.mean(axis=0)
    frames, truth = [], []
    for k, shift in enumerate((0.0, 0.4)):
        t = np.array([shift, 0.0, 400.0])
        frames.append(render(cam, Plane(np.eye(3), t), dot_pattern(cent, np.full(5, 1.2), (-10, -8), (10, 8)),
                             rng=np.random.default_rng(k), noise=1.0).astype(float))
        truth.append(cam.project(np.column_stack([cent, np.zeros(5)]) + t))
    targets = find_targets(frames[0])
    assert len(targets.centroids) == 5
    order = np.argmin(np.linalg.norm(targets.centroids[:, None] - truth[0][None], axis=2), axis=1)
    assert len(set(order)) == 5
    res = track_targets(frames, targets)
    assert np.all(res[1].mode == PTV_DIC)
    assert np.max(np.linalg.norm(res[1].positions - truth[1][order], axis=1)) < 0.1
