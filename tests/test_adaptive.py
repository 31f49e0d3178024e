"""Adaptive subsets: a low-texture band where the base subset fails is matched with grown subsets."""
import numpy as np
import pytest

from pcstrain.dic.adaptive import WEAK
from pcstrain.dic.engine import DICSettings, correlate
from pcstrain.errors import InputError
from pcstrain.synth.speckle import Speckle, render_speckle

SIZE = 160
U0, V0 = 0.4, -0.3


@pytest.fixture(scope="module")
def banded_pair():
    """Speckle with a blank band 28 px wide (x 66-94): a 21 px subset centred in it sees no texture,
    one near its edge only the edge."""
    sp = Speckle.random(SIZE, SIZE, radius=1.5, density=0.5, seed=3)
    c = sp.centres
    sp = Speckle.from_centres(c[(c[:, 0] < 66) | (c[:, 0] > 94)], 1.5)
    rng = np.random.default_rng(1)
    ref = render_speckle(sp, SIZE, SIZE, noise=1.0, rng=rng).astype(float)
    cur = render_speckle(sp, SIZE, SIZE, lambda x, y: (x - U0, y - V0), noise=1.0, rng=rng).astype(float)
    return ref, cur


def test_failed_subsets_grow_until_they_hold(banded_pair):
    ref, cur = banded_pair
    base = correlate(ref, cur, DICSettings(subset=21, step=8))
    res = correlate(ref, cur, DICSettings(subset=21, step=8, subset_max=41))
    x, y = res.centres[:, 0], res.centres[:, 1]
    band = (x >= 70) & (x <= 90) & (y >= 30) & (y <= 130)  # where a 41 px subset fits in the image
    assert band.sum() >= 20
    # At the base size the band fails: lost, or too uncertain to keep (sigma above WEAK x the field's).
    s0 = np.max(base.sigma, axis=1)
    limit = WEAK * np.nanmedian(s0[base.valid])
    assert np.all(~base.valid[band] | (s0[band] > limit))
    # Grown, every band point holds to 0.02 px (0.012 measured) and says which size it took.
    assert res.valid[band].all()
    assert np.max(np.abs(res.u[band] - U0)) <= 0.02 and np.max(np.abs(res.v[band] - V0)) <= 0.02
    assert np.all(res.subset[band] > 21) and np.all(res.subset <= 41) and np.all((res.subset - 21) % 4 == 0)
    far = (x < 45) | (x > 115)
    assert np.all(res.subset[far & res.valid] == 21)
    assert np.all(np.max(res.sigma[band], axis=1) <= limit)


def test_subset_max_below_subset_is_refused():
    with pytest.raises(InputError, match="--subset-max 19"):
        DICSettings(subset=21, subset_max=19)
