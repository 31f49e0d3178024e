"""Speckle design for a rig: a printable pattern of chosen speckle size and density,
rated by simulated DIC on artificially strained copies (1 % and 8 %, as the tyre paper does).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcstrain.dic.engine import DICSettings, correlate
from pcstrain.dic.speckle_quality import SpeckleReport, assess_speckle
from pcstrain.errors import InputError
from pcstrain.synth.speckle import Speckle, render_speckle


@dataclass
class SpeckleDesign:
    speckle: Speckle
    px_per_mm: float
    report: SpeckleReport
    strain_errors: dict[float, tuple[float, float]]  # strain -> (mean error, std) of exx

    def lines(self) -> list[str]:
        out = self.report.lines()
        for e, (m, s) in self.strain_errors.items():
            out.append(f"{100 * e:g} % stretch: exx error {1e6 * m:+.0f} microstrain mean, {1e6 * s:.0f} std")
        return out


def design_speckle(width_mm: float, height_mm: float, speckle_mm: float, px_per_mm: float, density: float = 0.5,
                   seed: int = 0) -> Speckle:
    """A random speckle in mm (blob diameter ``speckle_mm``) for a field of view of the given size."""
    if speckle_mm <= 0 or px_per_mm <= 0 or not 0 < density < 1:
        raise InputError("speckle design: need speckle size > 0, px_per_mm > 0 and 0 < density < 1")
    return Speckle.random(width_mm, height_mm, radius=speckle_mm / 2, density=density, seed=seed)


def print_image(speckle: Speckle, width_mm: float, height_mm: float, dpi: float = 600) -> np.ndarray:
    """The pattern rasterised for printing at ``dpi`` (black speckles on white)."""
    px_mm = dpi / 25.4
    w, h = int(round(width_mm * px_mm)), int(round(height_mm * px_mm))
    return render_speckle(speckle, w, h, lambda x, y: (x / px_mm, y / px_mm), dark=0, bright=255, noise=0.0,
                          supersample=2)


def rate_speckle(speckle: Speckle, width_mm: float, height_mm: float, px_per_mm: float, strains=(0.01, 0.08),
                 subset: int = 31, noise: float = 1.0, seed: int = 0) -> SpeckleDesign:
    """Render the pattern as the camera sees it, stretch it, and measure what DIC recovers."""
    w, h = int(width_mm * px_per_mm), int(height_mm * px_per_mm)
    rng = np.random.default_rng(seed)
    to_mm = lambda x, y: (x / px_per_mm, y / px_per_mm)  # noqa: E731
    ref = render_speckle(speckle, w, h, to_mm, noise=noise, rng=rng).astype(float)
    report = assess_speckle(ref, subset, noise)
    errors = {}
    cx = w / 2
    for e in strains:
        cur = render_speckle(speckle, w, h, lambda x, y, e=e: (((x - cx) / (1 + e) + cx) / px_per_mm, y / px_per_mm),
                             noise=noise, rng=rng).astype(float)
        res = correlate(ref, cur, DICSettings(subset=subset, step=max(subset // 2, 5)))
        exx = res.exx[res.valid]
        errors[e] = (float(np.mean(exx) - e), float(np.std(exx))) if len(exx) else (float("nan"), float("nan"))
    return SpeckleDesign(speckle, px_per_mm, report, errors)
