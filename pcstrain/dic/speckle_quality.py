"""Is a speckle pattern good enough? Mean intensity gradient, speckle size, predicted noise floor.

The displacement noise floor of a subset is sigma_u = sqrt(2) sigma / (sqrt(N) rms(dI/dx))
(both images carrying grey-level noise sigma, N pixels per subset); the mean intensity
gradient (Pan et al.) summarises the same information for the whole pattern. The
speckle size is the diameter at which the pattern's normalised autocorrelation falls
to one half.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcstrain.dic.interpolation import BSplineImage

#: Ranges a pattern should meet: speckles 3-8 px across, mean gradient >= 10 grey levels/px.
GOOD_SIZE_PX = (3.0, 8.0)
GOOD_MIG = 10.0
#: A predicted noise floor above this (px) along an axis leaves a subset no sub-pixel resolution there.
MAX_NOISE_PX = 0.1


@dataclass
class SpeckleReport:
    mean_gradient: float
    rms_gradient_x: float
    rms_gradient_y: float
    speckle_size_px: float
    noise_floor_px: float
    verdict: str

    def lines(self) -> list[str]:
        return [f"mean intensity gradient {self.mean_gradient:.1f} grey/px",
                f"speckle size {self.speckle_size_px:.1f} px (autocorrelation half width x 2)",
                f"predicted displacement noise {self.noise_floor_px:.4f} px", self.verdict]


def speckle_size(image: np.ndarray) -> float:
    """Diameter (px) where the radially averaged normalised autocorrelation drops to 0.5 (NaN for
    a constant image, which has no speckles)."""
    img = np.asarray(image, float)
    img = img - img.mean()
    F = np.fft.rfft2(img)
    ac = np.fft.irfft2(np.abs(F) ** 2, s=img.shape)
    if not ac.flat[0] > 0:
        return float("nan")
    ac = np.fft.fftshift(ac) / ac.flat[0]
    cy, cx = np.array(ac.shape) // 2
    reach = min(cy, cx, 64)
    # Mean of the profiles along x and y through the peak.
    prof = 0.5 * (ac[cy, cx:cx + reach] + ac[cy:cy + reach, cx])
    below = np.flatnonzero(prof < 0.5)
    if len(below) == 0:
        return float("inf")
    k = below[0]
    return float(2 * ((k - 1) + (prof[k - 1] - 0.5) / (prof[k - 1] - prof[k])))


def assess_speckle(image: np.ndarray, subset: int = 31, noise_sigma: float = 1.0) -> SpeckleReport:
    """Rate a pattern (an image of it, or a design rendered at the rig's scale)."""
    img = np.asarray(image, float)
    gx, gy = BSplineImage.from_image(img, 5).gradients_at_pixels()
    core = (slice(4, -4), slice(4, -4))
    mig = float(np.mean(np.hypot(gx[core], gy[core])))
    rx, ry = float(np.sqrt(np.mean(gx[core] ** 2))), float(np.sqrt(np.mean(gy[core] ** 2)))
    # Per axis: a pattern textured along one axis only matches nothing along the other.
    floors = {axis: float(np.sqrt(2) * noise_sigma / (subset * r)) if r > 0 else float("inf")
              for axis, r in (("x", rx), ("y", ry))}
    floor = max(floors.values())
    size = speckle_size(img)
    problems = []
    blind = [axis for axis, f in floors.items() if not f <= MAX_NOISE_PX]
    if blind:
        problems.append(f"no usable texture along {' and '.join(blind)} (predicted noise "
                        + ", ".join(f"{floors[a]:.3g} px" for a in blind) + ")")
    if size < GOOD_SIZE_PX[0]:
        problems.append(f"speckles too small ({size:.1f} px): aliasing will bias sub-pixel results")
    elif size > GOOD_SIZE_PX[1]:
        problems.append(f"speckles large ({size:.1f} px): use subsets of at least {int(4 * size) | 1} px")
    if mig < GOOD_MIG:
        problems.append(f"low contrast (mean gradient {mig:.1f} grey/px)")
    verdict = "good pattern" if not problems else "; ".join(problems)
    return SpeckleReport(mig, rx, ry, size, floor, verdict)
