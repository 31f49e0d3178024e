"""Radial-strain estimators through the cell at the triaxial paper's strain levels.

Ray-traced cell (demo rig cut to the specimen's window, noise 1 grey level), one
reference and compressed states at 0.01, 0.05, 0.1, 1 and 2.5 % axial strain (nu 0.3),
optionally shifted rigidly towards the cameras. Prints, per estimator and zone, the
zone-mean radial, axial and gauge strain errors and nu.

    python benchmarks/bench_triaxial_radial.py [--shift MM] [--step PX]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from pcstrain.analysis.cylinder import zone_strains
from pcstrain.analysis.strain import surface_strain
from pcstrain.camera.rig import Cell, Rig
from pcstrain.dic.engine import DICSettings
from pcstrain.points import PointSeries
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.synth.rigs import triaxial_window_rig
from pcstrain.synth.scenes import compressed_cell_images

CELL = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)
LEVELS = (0.0, -0.0001, -0.0005, -0.001, -0.01, -0.025)
NU = 0.3
ESTIMATORS = {"hoop": {}, "axis/frame": {"radial": "axis"}, "axis/reference": {"radial": "axis", "axis": "reference"}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shift", type=float, default=0.0, help="rigid shift towards the cameras (mm)")
    ap.add_argument("--step", type=int, default=10)
    args = ap.parse_args()
    rig = Rig(triaxial_window_rig().cameras, cell=CELL)
    towards = np.mean([c.center for c in rig.cameras.values()], axis=0)
    towards[2] = 0.0
    shift = args.shift * towards / np.linalg.norm(towards)
    t = time.perf_counter()
    images = compressed_cell_images(list(rig.cameras.values()), CELL, LEVELS, NU, shift=shift)
    t_render = time.perf_counter() - t
    t = time.perf_counter()
    recon = StereoReconstructor(rig, images[0], DICSettings(step=args.step))
    frames = [recon.frame0] + [recon.frame(im)[0] for im in images[1:]]
    t_recon = time.perf_counter() - t
    series = PointSeries.from_arrays(np.stack([f.points for f in frames]), valid=np.stack([f.valid for f in frames]))
    ea = np.array(LEVELS)
    print(f"rendered {len(LEVELS)} states x 2 cameras in {t_render:.0f} s, reconstructed in {t_recon:.0f} s; "
          f"{int(series.valid[0].sum())} points; shift {args.shift} mm towards the cameras")
    print("axial levels (%):", " ".join(f"{100 * e:g}" for e in ea[1:]))
    for name, kw in ESTIMATORS.items():
        for zone, z in zone_strains(surface_strain(series, "cylinder", **kw)).items():
            print(f"{name:15s} {zone:4s} radial err " + " ".join(f"{e:+.1e}" for e in (z.radial + NU * ea)[1:])
                  + " | nu " + " ".join(f"{v:.4f}" for v in (-z.radial / ea)[1:]))
    for zone, z in zone_strains(surface_strain(series, "cylinder")).items():
        print(f"{'axial':15s} {zone:4s} mean err   " + " ".join(f"{e:+.1e}" for e in (z.axial - ea)[1:])
              + " | gauge err " + " ".join(f"{e:+.1e}" for e in (z.axial_gauge - ea)[1:]) + f" | n {z.n_points[0]}")


if __name__ == "__main__":
    main()
