"""2-D DIC accuracy on analytic speckle (1024 x 1024, blobs ~3 px, noise 1 grey level, subset 31, step 10)."""
import numpy as np
import pytest

from pcstrain.dic.engine import DICSettings, Reference, correlate
from pcstrain.dic.icgn import NO_TEXTURE, NOT_REACHED
from pcstrain.dic.interpolation import BSplineImage
from pcstrain.dic.roi import roi_mask
from pcstrain.errors import InputError
from pcstrain.io.images import read_grey
from pcstrain.synth.speckle import Speckle, render_speckle

from conftest import shared

SIZE = 1024
NOISE = 1.0


@pytest.fixture(scope="module")
def speckle():
    return Speckle.random(SIZE, SIZE, radius=1.5, density=0.5, seed=11)


@pytest.fixture(scope="module")
def reference(speckle):
    return render_speckle(speckle, SIZE, SIZE, noise=NOISE, rng=np.random.default_rng(0)).astype(float)


def _current(speckle, inverse, seed=1):
    return render_speckle(speckle, SIZE, SIZE, inverse, noise=NOISE, rng=np.random.default_rng(seed)).astype(float)


def noise_floor(image: np.ndarray, subset: int, sigma: float, axis: int) -> float:
    """sigma_u = sqrt(2) sigma / (sqrt(N) rms dI/dx): both images noisy, N pixels per subset."""
    g = BSplineImage.from_image(image, 5).gradients_at_pixels()[axis]
    return float(np.sqrt(2) * sigma / (subset * np.sqrt(np.mean(g[40:-40, 40:-40] ** 2))))


def test_translation_bias_and_noise_floor(speckle, reference):
    u0, v0 = 0.37, -0.21
    res = correlate(reference, _current(speckle, lambda x, y: (x - u0, y - v0)))
    assert res.valid.all()
    assert abs(np.mean(res.u) - u0) <= 0.001 and abs(np.mean(res.v) - v0) <= 0.001  # 0.0006, 0.0007 measured
    for values, axis in ((res.u, 0), (res.v, 1)):
        floor = noise_floor(reference, 31, NOISE, axis)
        assert 0.0005 < floor < 0.003
        assert np.std(values) <= 1.3 * floor


@pytest.mark.parametrize("stretch, tolerance", [(0.01, 5e-6), (0.08, 5e-6)])  # measured 1.9 and 0.8e-6
def test_uniform_stretch(speckle, reference, stretch, tolerance):
    c = SIZE / 2
    res = correlate(reference, _current(speckle, lambda x, y: ((x - c) / (1 + stretch) + c, y)))
    assert res.valid.mean() > 0.85
    assert abs(np.nanmean(res.exx) - stretch) <= tolerance
    assert abs(np.nanmean(res.eyy)) <= tolerance
    # Points whose subsets leave the image are invalid, never extrapolated.
    assert np.all(np.isnan(res.u[~res.valid]))


def test_rotation_two_degrees(speckle, reference):
    th = np.radians(2.0)
    c = SIZE / 2

    def inverse(x, y):
        dx, dy = x - c, y - c
        return c + np.cos(th) * dx + np.sin(th) * dy, c - np.sin(th) * dx + np.cos(th) * dy

    res = correlate(reference, _current(speckle, inverse))
    X, Y = res.centres[:, 0] - c, res.centres[:, 1] - c
    u_true = np.cos(th) * X - np.sin(th) * Y - X
    v_true = np.sin(th) * X + np.cos(th) * Y - Y
    ok = res.valid
    assert ok.mean() > 0.9
    assert np.sqrt(np.mean((res.u[ok] - u_true[ok]) ** 2 + (res.v[ok] - v_true[ok]) ** 2)) < 0.005
    angle = np.degrees(np.arctan2(np.nanmean(res.params[ok, 4] - res.params[ok, 2]) / 2, 1 + np.nanmean(res.exx)))
    assert angle == pytest.approx(2.0, abs=0.005)


def _sinusoid(amplitude, period):
    k = 2 * np.pi / period

    def inverse(x, y):
        X = x.copy()
        for _ in range(30):  # x = X + A sin(kX): Newton for X
            X -= (X + amplitude * np.sin(k * X) - x) / (1 + amplitude * k * np.cos(k * X))
        return X, y
    return inverse


def test_sinusoidal_displacement_needs_second_order(speckle, reference):
    A, P = 1.0, 128.0
    cur = _current(speckle, _sinusoid(A, P))
    errors = {}
    for order in (1, 2):
        res = correlate(reference, cur, DICSettings(order=order))
        X = res.centres[:, 0].astype(float)
        ok = res.valid
        truth = A * np.sin(2 * np.pi * X / P)
        errors[order] = np.sqrt(np.mean((res.u[ok] - truth[ok]) ** 2))
        assert ok.mean() > 0.95
    assert errors[2] < 0.02 * A
    assert errors[2] < 0.5 * errors[1]


def test_blank_region_points_are_all_invalid(speckle, reference):
    # An unpainted patch of the surface: blank in material coordinates, so it moves too.
    cur = _current(speckle, lambda x, y: (x - 2.0, y + 1.0))
    ref = reference.copy()
    ref[300:600, 200:500] = 128.0
    cur[299:599, 202:502] = 128.0
    res = correlate(ref, cur)
    half = 15
    x, y = res.centres[:, 0], res.centres[:, 1]
    touches = (x + half >= 200) & (x - half < 500) & (y + half >= 300) & (y - half < 600)
    inside = (x - half >= 200) & (x + half < 500) & (y - half >= 300) & (y + half < 600)
    assert inside.sum() > 50
    assert not res.valid[inside].any() and np.all(np.isin(res.status[inside], (NO_TEXTURE, NOT_REACHED)))
    assert np.all(np.isnan(res.u[inside]))
    # Subsets only partly blank still hold texture: less precise (a few textured rows
    # carry the whole estimate) but measured, not invented.
    good = res.valid & touches
    err = np.abs(res.u[good] - 2.0)
    assert good.sum() > 50 and np.median(err) < 0.005 and err.max() < 0.1
    assert res.valid[~touches].all()


def test_reference_prepared_once_matches_many(speckle, reference):
    ref = Reference.prepare(reference, DICSettings(step=20))
    first = ref.match(_current(speckle, lambda x, y: (x - 2.0, y)))
    second = ref.match(_current(speckle, lambda x, y: (x - 2.3, y), seed=2), guess=first.params)
    assert np.allclose(np.nanmean(first.u), 2.0, atol=0.002) and np.allclose(np.nanmean(second.u), 2.3, atol=0.002)
    assert second.iterations.mean() < 4


def test_roi_polygon_and_mask(reference):
    mask = roi_mask(reference.shape, polygon=np.array([[100, 100], [900, 150], [500, 900]]))
    res = correlate(reference, reference, DICSettings(step=25), roi=mask)
    assert len(res.centres) > 50
    x, y = res.centres.T
    assert mask[y, x].all() and np.allclose(res.u[res.valid], 0, atol=1e-3)


def test_bad_input(reference, speckle):
    with pytest.raises(InputError, match="reference is 1024x1024 but current is 1000x1024"):
        correlate(reference, reference[:, :1000])
    with pytest.raises(InputError, match="not inside"):
        roi_mask(reference.shape, rect=(10, 10, 2000, 50))
    with pytest.raises(InputError, match="larger than the region of interest"):
        correlate(reference, reference, roi=roi_mask(reference.shape, rect=(10, 10, 30, 30)))
    other = render_speckle(Speckle.random(SIZE, SIZE, seed=99), SIZE, SIZE, rng=np.random.default_rng(5)).astype(float)
    with pytest.raises(InputError, match=r"no seed found: tried 5 subsets \(\(\d+,\d+\) ZNCC"):
        correlate(reference, other, DICSettings(step=50))


def test_dic_challenge_sample_14():
    """Averaged u profile against command.csv; DICe's criterion: ||avg - command|| <= 0.06 px."""
    folder = shared("dic_challenge_sample14")
    ref = read_grey(folder / "images" / "Sample14 Reference.tif")
    command = np.loadtxt(folder / "command.csv", delimiter=",")
    report = {}
    for level, col in (("L1", 1), ("L3", 3), ("L5", 5)):
        cur = read_grey(folder / "images" / f"Sample14 {level} Amp0.1b.tif")
        res = correlate(ref, cur, DICSettings(subset=35, step=25, order=2))
        xs = np.unique(res.centres[:, 0])
        avg = np.array([np.nanmean(res.u[res.centres[:, 0] == x]) for x in xs])
        report[level] = float(np.linalg.norm(avg - command[xs, col]))
    assert all(v <= 0.06 for v in report.values()), report


@pytest.fixture(scope="module")
def small_pair():
    n = 200
    sp = Speckle.random(n, n, radius=1.5, density=0.5, seed=5)
    ref = render_speckle(sp, n, n, noise=NOISE, rng=np.random.default_rng(0))
    cur = render_speckle(sp, n, n, lambda x, y: (x - 0.63, y + 0.28), noise=NOISE, rng=np.random.default_rng(1))
    return ref, cur  # uint8


def test_any_intensity_scale_gives_the_same_field(small_pair):
    """8-bit, 16-bit, float in [0, 1] or [0, 1000] and colour: the same displacements and valid points."""
    ref, cur = small_pair
    forms = {"uint8": lambda a: a, "uint16": lambda a: a.astype(np.uint16) * 257,
             "float [0,1]": lambda a: a / 255.0, "float [0,1000]": lambda a: a * (1000 / 255.0),
             "colour": lambda a: np.repeat(a[:, :, None], 3, axis=2)}
    settings = DICSettings(step=12)
    base = correlate(ref, cur, settings)
    assert base.valid.mean() > 0.95
    for name, form in forms.items():
        res = correlate(form(ref), form(cur), settings)
        assert np.array_equal(res.valid, base.valid), name
        assert np.nanmax(np.abs(res.u - base.u)) < 1e-6 and np.nanmax(np.abs(res.v - base.v)) < 1e-6, name
    # Identical float images in [0, 1] correlate perfectly (an absolute texture threshold refused them).
    same = correlate(ref / 255.0, ref / 255.0, settings)
    assert same.valid.all() and np.nanmax(np.abs(same.u)) < 1e-6


def test_roi_is_all_that_is_prefiltered(small_pair, monkeypatch):
    """A small ROI in a large image: only the ROI and the margin its subsets need are prefiltered,
    and the field is the one the whole image gives."""
    from pcstrain.dic.engine import ALLOWANCE, APRON
    from pcstrain.dic.interpolation import BSplineImage as B

    ref, cur = small_pair
    big_ref = np.zeros((1200, 1400), np.uint8)
    big_cur = np.zeros_like(big_ref)
    big_ref[500:700, 600:800] = ref
    big_cur[500:700, 600:800] = cur
    rect = (640, 540, 760, 660)  # x0, y0, x1, y1: 121 x 121 px inside the speckle
    areas = []
    original = B.from_image.__func__

    def recording(cls, image, order=3):
        areas.append(np.shape(image))
        return original(cls, image, order)

    monkeypatch.setattr(B, "from_image", classmethod(recording))
    settings = DICSettings(step=10)
    res = correlate(big_ref, big_cur, settings, roi=roi_mask(big_ref.shape, rect=rect))
    monkeypatch.undo()
    side = 121 + 2 * (APRON + ALLOWANCE + settings.half + 8)
    assert len(areas) == 2 and all(h <= side and w <= side for h, w in areas), areas
    assert res.valid.all()
    # The same ROI of the speckle alone (its crops now cut by the image's edges instead).
    alone = correlate(ref, cur, settings, roi=roi_mask(ref.shape, rect=(40, 40, 160, 160)))
    assert np.array_equal(alone.centres + [600, 500], res.centres)
    assert np.max(np.abs(alone.u - res.u)) < 1e-9 and np.max(np.abs(alone.v - res.v)) < 1e-9


@pytest.mark.parametrize("order", [1, 2])
def test_subset_factors_match_steepest_descent_images(order):
    """The one-pass Hessian factor and reference sums equal J^T J, J^T (f - mean) and J^T 1 built
    from the steepest-descent images J pixel by pixel, on random data."""
    from pcstrain.dic.icgn import basis, n_params, subset_factors

    rng = np.random.default_rng(3)
    img, gx, gy = (rng.normal(size=(40, 50)) for _ in range(3))
    half, origin = 5, np.array([3, 2], np.int64)
    centres = np.array([[12, 10], [30, 25], [40, 18]], np.int64)
    npar = n_params(order)
    L = np.empty((3, npar, npar))
    ok = np.empty(3, np.bool_)
    sums = np.empty((3, 2 + 2 * npar))
    subset_factors(img, gx, gy, origin, centres, half, basis(order), L, ok, sums)
    d = np.arange(-half, half + 1.0)
    dy, dx = (a.ravel() for a in np.meshgrid(d, d, indexing="ij"))
    phi = np.column_stack([w * dx ** i * dy ** j for w, i, j in basis(order)])
    for k, (x, y) in enumerate(centres - origin):
        sl = np.s_[y - half:y + half + 1, x - half:x + half + 1]
        f, fx, fy = img[sl].ravel(), gx[sl].ravel(), gy[sl].ravel()
        J = np.hstack([fx[:, None] * phi, fy[:, None] * phi])
        assert ok[k]
        np.testing.assert_allclose(L[k] @ L[k].T, J.T @ J, rtol=1e-10, atol=1e-9)
        expected = np.r_[f.mean(), np.linalg.norm(f - f.mean()), J.T @ (f - f.mean()), J.sum(axis=0)]
        np.testing.assert_allclose(sums[k], expected, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("shape", [(64, 80), (7, 9), (3, 2), (1, 5), (40, 1)])
def test_prefilter_is_scipys_gaussian_filter_at_every_border(shape):
    from scipy.ndimage import gaussian_filter

    from pcstrain.dic.preprocess import prefilter

    img = np.random.default_rng(3).uniform(0, 255, shape)
    for sigma in (0.4, 0.8, 2.5):
        assert np.abs(prefilter(img, sigma) - gaussian_filter(img, sigma)).max() < 1e-9


def test_current_coefficients_are_made_once_when_the_field_reaches_the_image_edge(monkeypatch):
    """Subsets moved to within a few px of the image's edge: the coefficients already reach the edge, so
    they are not remade for each sub-pixel change of the field's extent."""
    from pcstrain.dic.interpolation import BSplineImage as B

    n = 160
    sp = Speckle.random(n, n, radius=1.5, density=0.5, seed=5)
    ref = render_speckle(sp, n, n, noise=NOISE, rng=np.random.default_rng(0))
    cur = render_speckle(sp, n, n, lambda x, y: (x - 1.6, y + 1.3), noise=NOISE, rng=np.random.default_rng(1))
    prepared = Reference.prepare(ref, DICSettings(step=10))
    made = []
    original = B.from_image.__func__
    monkeypatch.setattr(B, "from_image", classmethod(lambda cls, image, order=3: made.append(1) or original(cls, image, order)))
    res = prepared.match(cur)
    assert len(made) == 1
    inner = res.valid[res.centres[:, 0] < n - 25]
    assert inner.all() and np.nanmax(np.abs(res.u - 1.6)) < 0.02 and np.nanmax(np.abs(res.v + 1.3)) < 0.02


@pytest.mark.parametrize("interp", [3, 5])
@pytest.mark.parametrize("order", [1, 2])
def test_subset_pass_sums_equal_pixel_by_pixel_samples(interp, order):
    """One IC-GN pass's sums over a warped subset equal those of the interpolant sampled pixel by
    pixel, on random coefficients and warps whose taps change along rows (strain, rotation, the
    vertex of a quadratic inside a row) as well as on whole-pixel shifts."""
    from pcstrain.dic.icgn import _pass, basis, n_params

    rng = np.random.default_rng(7)
    coef = rng.normal(size=(90, 100))
    ref, gx, gy = (rng.normal(size=(40, 40)) for _ in range(3))
    half, rx, ry, fm = 7, 20, 19, 0.3
    window = np.array([2, 2, 95, 85], np.int64)
    npar = n_params(order)
    nb = npar // 2
    spline = BSplineImage(coef, interp)
    d = np.arange(-half, half + 1.0)
    dy, dx = (a.ravel() for a in np.meshgrid(d, d, indexing="ij"))
    phi = np.column_stack([w * dx ** i * dy ** j for w, i, j in basis(order)])
    sl = np.s_[ry - half:ry + half + 1, rx - half:rx + half + 1]
    f, fx, fy = ref[sl].ravel() - fm, gx[sl].ravel(), gy[sl].ravel()
    for scale in (0.0, 0.02, 0.1):
        for _ in range(20):
            p = rng.normal(0.0, scale, npar)
            p[0], p[nb] = rng.uniform(-3, 3, 2) if scale else rng.integers(-3, 3, 2)
            cx, cy = 50.0, 45.0
            u = phi @ p[:nb]
            v = phi @ p[nb:]
            g = spline.sample(cx + dx + u, cy + dy + v) - fm
            expected = np.r_[g.sum(), g @ g, f @ g, (fx * g) @ phi, (fy * g) @ phi]
            acc = np.empty(3 + npar)
            assert _pass(coef.ravel(), coef.shape[1], interp, window, half, order, p, cx, cy, ref, gx, gy, rx, ry, fm,
                         acc)
            np.testing.assert_allclose(acc, expected, rtol=1e-11, atol=1e-9 * np.abs(expected).max())
