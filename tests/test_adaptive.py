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
    with pytest.raises(InputError, match="`subset_max` 19"):
        DICSettings(subset=21, subset_max=19)


def test_dic_cli_subset_max_writes_sizes_and_the_quality_map_draws_them(banded_pair, tmp_path, capsys):
    import cv2
    import pandas as pd

    from pcstrain.render.plots import quality_map
    from test_cli_calibrate import _assert_one_line_error, _run

    ref, cur = banded_pair
    for name, img in (("ref.png", ref), ("cur.png", cur)):
        cv2.imwrite(str(tmp_path / name), np.clip(np.round(img), 0, 255).astype(np.uint8))
    out = tmp_path / "out.csv"
    args = ["dic", str(tmp_path / "ref.png"), str(tmp_path / "cur.png"), "-o", str(out),
            "--subset", "21", "--step", "8"]
    code, _, err = _run(args + ["--subset-max", "41"], capsys)
    assert code == 0, err
    df = pd.read_csv(out)
    assert list(df.columns)[-1] == "subset" and df.subset.max() > 21 and set(df.subset) <= set(range(21, 42, 4))
    band = (df.x >= 70) & (df.x <= 90) & (df.y >= 30) & (df.y <= 130)
    assert (df.valid[band] == 1).all()
    quality_map(df.x.to_numpy(), df.y.to_numpy(), df.zncc.to_numpy(), df.valid.to_numpy() == 1, tmp_path / "q.png",
                subset=df.subset.to_numpy())
    assert (tmp_path / "q.png").stat().st_size > 0
    code, _, err = _run(args + ["--subset-max", "15"], capsys)
    _assert_one_line_error(code, err, "--subset-max 15")
    assert not out.with_name("out.csv.tmp").exists()
