"""Bias and noise of the zone strains, nu and E_sec through the cell, over repeated noise draws.

The ray-traced cell of ``tests/test_triaxial_cell.py`` (560 x 512 window, step 10) is
rendered once noise-free (16-bit, so unquantised); every draw adds fresh noise of 1 grey
level to every image, reference included, rounds to 8 bits and reconstructs. Printed per
zone and estimator: the mean (bias), standard deviation and largest error over the draws
at 0.01, 0.1 and 1 % axial strain, then nu at 0.1 % and E_sec at 0.01 % from each pair of
radial and axial estimators (%), H zone.

    python benchmarks/bench_triaxial_noise.py [--draws 10] [--prefilter 0.8]
"""
from __future__ import annotations

import argparse

import numpy as np

from pcstrain.analysis.cylinder import zone_strains
from pcstrain.analysis.strain import surface_strain
from pcstrain.camera.rig import Cell, Rig
from pcstrain.dic.engine import DICSettings
from pcstrain.points import PointSeries
from pcstrain.stereo import reconstruct
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.synth.render import render
from pcstrain.synth.rigs import triaxial_window_rig
from pcstrain.synth.scenes import CylinderSpecimen, ThroughCell, specimen_speckle

CELL = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)
LEVELS = np.array([0.0, -0.0001, -0.001, -0.01])
NU = 0.3
RADIAL = {"hoop mean": "radial", "fit": "radial_fit"}
AXIAL = {"band gauge": "axial_gauge", "fit": "axial_fit"}


def clean_images(rig: Rig) -> np.ndarray:
    """(states, cameras, h, w) noise-free grey levels, to 1/256."""
    spec = CylinderSpecimen()
    speckle = specimen_speckle(spec, 0.4, seed=3)
    return np.array([[render(c, ThroughCell(spec.deformed(axial=ea, radial=-NU * ea), CELL), speckle.evaluate,
                             supersample=2, noise=0.0, dark=30.0 * 256, bright=220.0 * 256, background=15.0 * 256,
                             bits=16) / 256.0 for c in rig.cameras.values()] for ea in LEVELS])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=10)
    ap.add_argument("--prefilter", type=float, default=reconstruct.TRACK_PREFILTER,
                    help="the tracking prefilter (px; 0 shows the interpolation bias it removes)")
    ap.add_argument("--seed", type=int, default=100)
    args = ap.parse_args()
    reconstruct.TRACK_PREFILTER = args.prefilter
    rig = Rig(triaxial_window_rig().cameras, cell=CELL)
    clean = clean_images(rig)
    rng = np.random.default_rng(args.seed)
    errors: dict[tuple[str, str], list[np.ndarray]] = {}
    for _ in range(args.draws):
        images = np.clip(np.round(clean + rng.normal(0.0, 1.0, clean.shape)), 0, 255)
        recon = StereoReconstructor(rig, list(images[0]), DICSettings(step=10))
        frames = [recon.frame0] + [recon.frame(list(im))[0] for im in images[1:]]
        series = PointSeries.from_arrays(np.stack([f.points for f in frames]), valid=np.stack([f.valid for f in frames]))
        for zone, z in zone_strains(surface_strain(series, "cylinder")).items():
            for name, attr in RADIAL.items():
                errors.setdefault((zone, "radial " + name), []).append(getattr(z, attr))
            for name, attr in AXIAL.items():
                errors.setdefault((zone, "axial " + name), []).append(getattr(z, attr))
    print(f"{args.draws} noise draws, prefilter {args.prefilter} px; errors at axial "
          + ", ".join(f"{100 * -e:g} %" for e in LEVELS[1:]))
    for (zone, name), values in errors.items():
        truth = -NU * LEVELS if name.startswith("radial") else LEVELS
        e = np.array(values)[:, 1:] - truth[1:]
        print(f"{zone:4s} {name:18s} mean " + " ".join(f"{v:+.1e}" for v in e.mean(0)) + " | sd "
              + " ".join(f"{v:.1e}" for v in e.std(0)) + " | max " + " ".join(f"{v:.1e}" for v in np.abs(e).max(0)))
    for rname in RADIAL:
        for aname in AXIAL:
            er, ea = (np.array(errors[("H", k)]) for k in ("radial " + rname, "axial " + aname))
            nu = 100 * (-er[:, 2] / ea[:, 2] / NU - 1)
            E = 100 * (LEVELS[1] / ea[:, 1] - 1)
            print(f"H nu at 0.1 % ({rname} / {aname}): mean {nu.mean():+.2f} sd {nu.std():.2f} max {np.abs(nu).max():.2f} %"
                  f" | E_sec at 0.01 % ({aname}): mean {E.mean():+.2f} sd {E.std():.2f} max {np.abs(E).max():.2f} %")


if __name__ == "__main__":
    main()
