"""Tyre contact-patch analysis: inner-liner strain seen by the paper's wide-angle rig inside the tyre.

The tyre paper's Table 2 rig (pan 59.2 degrees, baseline 346.8 mm, 230.8 mm above the
patch) with 90-degree lenses (729 px, rational distortion model, ~10 % barrel at the
corners) looks at a speckled inner liner. Under vertical load F the road pushes the
liner up into a flat contact patch (5 mm per kN, 20 mm at 4 kN), and along the
liner the patch is compressed at its centre and stretched at its leading and trailing
edges, e_xx = k F (1 - 2 s^2) exp(-s^2 - q^2) (s, q: longitudinal and lateral distance
from the patch centre over its half-lengths): a known field rendered exactly into both
cameras. The app then runs the command line as a lab would: `pcstrain reconstruct`,
`pcstrain strain` and `pcstrain contact-patch` (sections, peaks, maps per load on one
colour scale, force correlation, vertical stiffness), and compares with the truth.

    python apps/tyre_contact_patch.py [OUTDIR] [--quick]
"""
from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

import pcstrain
from pcstrain.io import save_rig
from pcstrain.render import load_plot
from pcstrain.synth import DeflectedLiner, Speckle, liner_images, liner_roi, paper_rig

LOADS_KN = (0.0, 1.0, 2.0, 3.0, 4.0)
K_PER_KN = -0.003  # centre strain per kN
DEFLECTION_PER_KN = 5.0  # mm
HALF_LENGTH, HALF_WIDTH = 30.0, 30.0  # mm, the strain field's
SPECKLED = (70.0, 45.0)  # half-extents of the speckled liner (mm of arc, mm lateral)


def displacement(load: float):
    """Longitudinal displacement (mm of arc) whose derivative is the patch strain."""
    def u(A, B):
        s, q = A / HALF_LENGTH, B / HALF_WIDTH
        return K_PER_KN * load * HALF_LENGTH * s * np.exp(-s * s - q * q)
    return u


def patch_strain(A: np.ndarray, B: np.ndarray, load: float) -> np.ndarray:
    s, q = A / HALF_LENGTH, B / HALF_WIDTH
    return K_PER_KN * load * (1 - 2 * s * s) * np.exp(-s * s - q * q)


def _pcstrain(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "pcstrain", "--quiet", *args], check=True)


def run(outdir: Path, loads: tuple[float, ...], step: int = 8) -> dict:
    outdir.mkdir(parents=True, exist_ok=True)
    rig, R0, t0 = paper_rig("rational")
    save_rig(rig, outdir / "calibration.json")
    ref = DeflectedLiner(R0, t0)
    speckle = Speckle.random(2 * SPECKLED[0], 2 * SPECKLED[1], radius=0.7, density=0.5, seed=5)
    rng = np.random.default_rng(0)
    (outdir / "images").mkdir(exist_ok=True)
    for k, load in enumerate(loads):
        liner = ref.deformed(DEFLECTION_PER_KN * load, 0.0, displacement(load))
        for name, img in zip(rig.names, liner_images(rig, liner, speckle, SPECKLED, rng=rng)):
            cv2.imwrite(str(outdir / "images" / f"{name}_{k:02d}.png"), img)
    ys, xs = np.nonzero(liner_roi(rig.reference, ref, SPECKLED, inset=12.0))
    with open(outdir / "force.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "force_kn", "deflection_mm"])
        w.writerows([k, load, DEFLECTION_PER_KN * load] for k, load in enumerate(loads))
    # Second-order subsets: the patch's strain varies within a subset, and first order reads its peak low.
    _pcstrain("reconstruct", "--calibration", str(outdir / "calibration.json"),
              "--left", str(outdir / "images" / "left_*.png"), "--right", str(outdir / "images" / "right_*.png"),
              "-o", str(outdir / "run"), "--step", str(step), "--order", "2",
              "--roi", f"{xs.min()},{ys.min()},{xs.max()},{ys.max()}")
    _pcstrain("strain", "--points", str(outdir / "run" / "points.csv"), "--surface", "plane",
              "-o", str(outdir / "strain.csv"))
    centre = ref.position([0.0], [0.0])[0]  # the patch centre, known from the rig's design
    # 3-point average: points lie ~3.5 mm apart along the liner here, and 5 would flatten the centre.
    _pcstrain("contact-patch", "--strain", str(outdir / "strain.csv"), "-o", str(outdir), "--band", "-2:2", "--smooth", "3",
              "--force", str(outdir / "force.csv"), "--centre", ",".join(f"{v:.6f}" for v in centre))
    summary = json.loads((outdir / "contact_patch.json").read_text())
    peaks = pd.read_csv(outdir / "peaks.csv")
    sections = pd.read_csv(outdir / "sections.csv")
    points = pd.read_csv(outdir / "strain.csv")
    ref_pts = points[points.frame == 0].set_index("id")[["X", "Y", "Z"]]
    rows = []
    for k, load in enumerate(loads):
        sec = sections[(sections.frame == k) & (sections.component == "e_xx")]
        material = ref.material(ref_pts.loc[sec.id].to_numpy())
        truth = patch_strain(material[:, 0], material[:, 1], load)
        rows.append({"frame": k, "load_kN": load, "centre_strain": summary["at_origin"]["e_xx"][k],
                     "edge_strain": float(np.nanmax(sec.smooth)) if k else 0.0,
                     "rms_error_vs_truth": float(np.sqrt(np.nanmean((sec.raw.to_numpy() - truth) ** 2))),
                     "peaks": int(((peaks.frame == k) & (peaks.component == "e_xx")).sum())})
    centre_strain = np.array([r["centre_strain"] for r in rows])
    fit = pcstrain.force_correlation(centre_strain, np.arange(len(loads)), np.array(loads), np.arange(len(loads)))
    load_plot(centre_strain, np.array(loads), fit.slope, fit.intercept, fit.r2, outdir / "load_vs_strain.png",
              "centre strain e_xx", "vertical load (kN)")
    with open(outdir / "truth.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    pcstrain.write_report(outdir, "Tyre contact-patch analysis")
    return {"rows": rows, "fit": fit, "last": len(loads) - 1,
            "stiffness": summary["vertical_stiffness_per_mm"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir", nargs="?", default="tyre_contact_patch_out", type=Path)
    ap.add_argument("--quick", action="store_true", help="three loads instead of five")
    args = ap.parse_args()
    out = run(args.outdir, LOADS_KN[::2] if args.quick else LOADS_KN)
    for r in out["rows"]:
        print(f"{r['load_kN']:4.1f} kN: centre e_xx {r['centre_strain']:+.5f} (true {K_PER_KN * r['load_kN']:+.5f}), "
              f"edge {r['edge_strain']:+.5f}, section error {r['rms_error_vs_truth']:.1e}, {r['peaks']} peaks")
    fit = out["fit"]
    print(f"load = {fit.slope:.1f} kN per unit strain x e_centre + {fit.intercept:.3f} (R^2 {fit.r2:.5f}); "
          f"true slope {1 / K_PER_KN:.1f}; vertical stiffness {out['stiffness']:.3f} kN/mm "
          f"(true {1 / DEFLECTION_PER_KN:.3f})")
    print(f"wrote {args.outdir / 'report.html'}, sections.csv, peaks.csv, section_e_xx.png, load_vs_strain.png, maps/")


if __name__ == "__main__":
    main()
