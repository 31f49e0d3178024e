"""Tyre contact-patch analysis: inner-liner strain seen by a wide-baseline pair inside the tyre.

The tyre paper's rig (pan 59 degrees, baseline 350 mm, 230 mm from the liner) looks at
a speckled patch of inner liner. Under vertical load F the patch is compressed
longitudinally at its centre and stretched at its leading and trailing edges,
e_xx = k F (1 - 2 s^2) exp(-s^2 - q^2) (s, q: longitudinal and lateral distance from
the patch centre over its half-lengths), a known field rendered exactly into both
cameras. For each load the app reconstructs the liner in 3-D, computes CST strains in
the surface, takes the longitudinal section through the patch centre (raw, smoothed,
peaks), correlates peak strain with force and maps e_xx. Built on the public API only.

    python apps/tyre_contact_patch.py [OUTDIR] [--quick]
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import cv2
import numpy as np

import pcstrain
from pcstrain.mesh.surfaces import fit_plane, plane_coords
from pcstrain.render.plots import field_map, load_plot, section_plot
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import tyre_rig
from pcstrain.synth.speckle import Speckle

LOADS_KN = (0.0, 1.0, 2.0, 3.0, 4.0)
K_PER_KN = -0.003  # centre strain per kN
HALF_LENGTH, HALF_WIDTH = 12.0, 20.0  # mm
CENTRE = (60.0, 50.0)  # patch centre in the liner's material coordinates (mm)


def rig_and_plane():
    rig, R0, t0 = tyre_rig()  # world frame = the left camera's, as calibration.json has it
    return rig, Plane(R0, R0 @ np.array([-CENTRE[0], -CENTRE[1], 0.0]) + t0)


def displacement(a: np.ndarray, b: np.ndarray, load: float) -> np.ndarray:
    """Longitudinal displacement whose derivative is the patch strain above."""
    s, q = (a - CENTRE[0]) / HALF_LENGTH, (b - CENTRE[1]) / HALF_WIDTH
    return K_PER_KN * load * HALF_LENGTH * s * np.exp(-s * s - q * q)


def patch_strain(a: np.ndarray, b: np.ndarray, load: float) -> np.ndarray:
    s, q = (a - CENTRE[0]) / HALF_LENGTH, (b - CENTRE[1]) / HALF_WIDTH
    return K_PER_KN * load * (1 - 2 * s * s) * np.exp(-s * s - q * q)


def run(outdir: Path, loads: tuple[float, ...], step: int = 8) -> dict:
    outdir.mkdir(parents=True, exist_ok=True)
    rig, plane = rig_and_plane()
    speckle = Speckle.random(120, 100, radius=0.3, density=0.5, seed=5)
    rng = np.random.default_rng(0)
    frames = []
    for k, load in enumerate(loads):
        def pattern(a_cur, b, load=load):
            a = a_cur.copy()
            for _ in range(6):  # material coordinate of the current point (fixed point: |du/da| << 1)
                a = a_cur - displacement(a, b, load)
            return speckle.evaluate(a, b)

        paths = []
        for name, cam in rig.cameras.items():
            p = outdir / "images" / f"{name}_{k:02d}.png"
            p.parent.mkdir(exist_ok=True)
            cv2.imwrite(str(p), render(cam, plane, pattern, rng=rng, supersample=2))
            paths.append(p)
        frames.append(paths)
    roi = np.zeros((768, 1024), bool)
    roi[120:660, 560:1000] = True
    # Second-order subsets: the patch's strain varies within a subset, and first order reads its peak ~8 % low.
    series = pcstrain.reconstruct_series(rig, frames, outdir, pcstrain.DICSettings(step=step, order=2), roi)
    field = pcstrain.surface_strain(series, "plane")
    # Section coordinates: the liner's own plane, centred on the patch.
    xy = plane_coords(series.reference, fit_plane(series.reference[np.all(np.isfinite(series.reference), axis=1)]))
    ab = (series.reference - plane.t) @ plane.R[:, :2]
    centre_xy = np.nanmean(xy[np.hypot(ab[:, 0] - CENTRE[0], ab[:, 1] - CENTRE[1]) < 3], axis=0)
    xy = xy - centre_xy
    last = len(loads) - 1
    (outdir / "maps").mkdir(exist_ok=True)
    sections, peaks, rows = {}, {}, []
    limits = tuple(np.nanpercentile(field["e_xx"][1:], [1, 99]))
    for k, load in enumerate(loads):
        sec = pcstrain.section(xy, field["e_xx"][k], (-2.0, 2.0), smooth=3)
        found = pcstrain.find_section_peaks(sec, prominence=0.2 * abs(K_PER_KN) * max(load, 1e-9))
        if k:
            sections[f"{load:g} kN"], peaks[f"{load:g} kN"] = sec, found
        truth = patch_strain(ab[sec.index, 0], ab[sec.index, 1], load)
        rows.append({"frame": k, "load_kN": load, "centre_strain": float(np.nanmin(sec.smooth)) if k else 0.0,
                     "edge_strain": float(np.nanmax(sec.smooth)) if k else 0.0,
                     "rms_error_vs_truth": float(np.sqrt(np.nanmean((sec.raw - truth) ** 2))), "peaks": len(found)})
        if k:  # every load with the same colour limits, so the maps compare
            field_map(xy[:, 0], xy[:, 1], field["e_xx"][k], outdir / "maps" / f"e_xx_{k:02d}.png", "e_xx", limits,
                      f"{load:g} kN", "longitudinal (mm)", "lateral (mm)")
    pcstrain.animate([outdir / "maps" / f"e_xx_{k:02d}.png" for k in range(1, len(loads))], outdir / "e_xx.gif")
    section_plot(sections, outdir / "section_e_xx.png", "e_xx", peaks, "longitudinal section through the patch centre")
    centre = np.array([r["centre_strain"] for r in rows])
    fit = pcstrain.force_correlation(centre, np.arange(len(loads)), np.array(loads), np.arange(len(loads)))
    load_plot(centre, np.array(loads), fit.slope, fit.intercept, fit.r2, outdir / "load_vs_strain.png",
              "centre strain e_xx", "vertical load (kN)")
    with open(outdir / "sections.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    pcstrain.write_report(outdir, "Tyre contact-patch analysis")
    return {"rows": rows, "fit": fit, "last": last}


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
          f"true slope {1 / K_PER_KN:.1f}")
    print(f"wrote {args.outdir / 'report.html'}, sections.csv, section_e_xx.png, load_vs_strain.png, maps/ and e_xx.gif")


if __name__ == "__main__":
    main()
