"""DICe's static real stereo rig (dice_stereo_static_calB): 3-D displacement noise between
frames of a specimen that does not move, against DICe's own gold results there."""
import numpy as np
from scipy.io import netcdf_file

from conftest import shared
from pcstrain.dic.engine import DICSettings
from pcstrain.dic.roi import roi_mask
from pcstrain.io.imports import import_calibration
from pcstrain.io.images import read_grey
from pcstrain.stereo.reconstruct import StereoReconstructor

FRAMES = 4


def _gold_displacements(path):
    with netcdf_file(path, "r", mmap=False) as f:
        names = [b"".join(r).decode().strip("\x00 ") for r in f.variables["name_nod_var"][:]]
        var = lambda n: np.array(f.variables[f"vals_nod_var{names.index(n) + 1}"][:])  # noqa: E731
        U = np.stack([var(f"MODEL_DISPLACEMENT_{a}") for a in "XYZ"], axis=-1)
        sigma = var("SIGMA")
    return U[:, np.all(sigma >= 0, axis=0) & np.all(np.isfinite(U), axis=(0, 2))]


def _noise(u):
    """RMS scatter of displacements about their mean (the mean is the rig's drift, not noise)."""
    return float(np.sqrt(np.mean(np.sum((u - u.mean(axis=0)) ** 2, axis=1))))


def test_static_noise_no_worse_than_dice():
    """Like for like (no prefilter, as DICe) no noisier than DICe; the default tracking prefilter, which
    removes the interpolant's sub-pixel bias from small strains, costs at most 10 % more noise (1.06x)."""
    root = shared("dice_stereo_static_calB")
    rig = import_calibration(root / "cal.xml")
    images = [[read_grey(root / "images" / f"img_{k:04d}_{c}.tif") for c in (0, 1)] for k in range(FRAMES)]
    roi = roi_mask((800, 1280), rect=(160, 300, 1100, 540))  # DICe's roi.dat
    gold = _gold_displacements(root / "gold" / "DICe_solution_list.e")
    for track, allowance in ((0.0, 1.0), (None, 1.1)):
        extra = {} if track is None else {"track_prefilter": track}
        recon = StereoReconstructor(rig, images[0], DICSettings(subset=27, step=10), roi, **extra)  # DICe's subset
        f0 = recon.frame0
        assert f0.valid.mean() > 0.95
        for k in range(1, FRAMES):
            f, _ = recon.frame(images[k])
            ok = f0.valid & f.valid
            u = f.points[ok] - f0.points[ok]
            assert ok.mean() > 0.95
            assert _noise(u) <= allowance * _noise(gold[k]), (track, k)
            # The rig's small drift between frames is measured alike by both.
            assert np.abs(u.mean(axis=0) - gold[k].mean(axis=0)).max() < 0.001
