"""Triaxial test report: small-strain unload-reload cycles, then loading to large strain.

A speckled specimen in a water-filled cell (the demo's rig) follows a hyperbolic soil
curve, E_sec = E0 / (1 + |e_a| / e_ref), with Poisson bulging that turns into
barrelling at large strain. Every stage is ray-traced into both cameras,
reconstructed through the wall, and reported as the triaxial paper does: axial and
radial strain over the whole height H and the middle third H/3 (the gauge over the
same material points in every stage and the zone-mean radial strain, both from the fit of
the zone's displacement field; beside them the means of the point strains), E_sec and nu
per stage (its Table 1), E_sec against log axial strain, and strain maps at large strain.
Built on pcstrain's public API only.

    python apps/triaxial_report.py [OUTDIR] [--quick]
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import cv2
import numpy as np

import pcstrain
from pcstrain.dic import roi_mask
from pcstrain.mesh import unroll
from pcstrain.render import modulus_plot, unrolled_map
from pcstrain.synth import CylinderSpecimen, render_specimen, specimen_speckle, triaxial_rig

CELL = pcstrain.Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)
E0_KPA, E_REF, POISSON = 80_000.0, 0.002, 0.3
#: Axial strain of each stage (compression negative): unload-reload cycles, then large strain.
STAGES = (0.0, -0.0002, 0.0, -0.0005, 0.0, -0.001, -0.002, -0.005, -0.01, -0.02)
QUICK_STAGES = (0.0, -0.0005, 0.0, -0.005, -0.02)


def deviator_kpa(axial: np.ndarray) -> np.ndarray:
    """The specimen's stress-strain curve (compression positive)."""
    e = np.abs(np.asarray(axial, float))
    return E0_KPA * e / (1 + e / E_REF)


def run(outdir: Path, stages: tuple[float, ...], step: int = 14) -> list[dict]:
    outdir.mkdir(parents=True, exist_ok=True)
    rig = pcstrain.Rig(triaxial_rig().cameras, cell=CELL)
    specimen = CylinderSpecimen()
    speckle = specimen_speckle(specimen, 0.4, seed=3)
    rng = np.random.default_rng(0)
    frames = []
    for k, ea in enumerate(stages):
        # Barrelling grows with the plastic part of the strain: the middle bulges more than the ends.
        state = specimen.deformed(axial=ea, radial=-POISSON * ea, barrel=0.5 * max(0.0, -ea - 0.002))
        paths = []
        for name, cam in rig.cameras.items():
            p = outdir / "images" / f"{name}_{k:02d}.png"
            p.parent.mkdir(exist_ok=True)
            cv2.imwrite(str(p), render_specimen(cam, state, speckle, CELL, rng=rng))
            paths.append(p)
        frames.append(paths)
    region = roi_mask((1024, 1280), rect=(380, 60, 900, 960))
    series = pcstrain.reconstruct_series(rig, frames, outdir, pcstrain.DICSettings(step=step), region)
    field = pcstrain.surface_strain(series, "cylinder")
    zones = pcstrain.zone_strains(field)
    stress = deviator_kpa(np.array(stages))
    rows, axials, moduli = [], {"global": np.array(stages)}, {}
    E_global, _ = pcstrain.secant_modulus(stress, np.array(stages), np.full(len(stages), np.nan))
    moduli["global"] = E_global
    for name, z in zones.items():
        # The zone's gauge (the change of length between its end rings, the same material points in every
        # stage, as LVDTs read it) and its radial strain, both from the fit of its whole displacement field.
        gauge, radial = pcstrain.zone_axial(z), pcstrain.zone_radial(z)
        E, nu = pcstrain.secant_modulus(stress, gauge, radial)
        axials[name], moduli[name] = gauge, E
        for k, ea in enumerate(stages):
            rows.append({"stage": k, "zone": name, "applied_axial": ea, "axial_gauge": gauge[k], "axial": z.axial[k],
                         "radial": radial[k], "radial_mean": z.radial[k],
                         "deviator_kPa": stress[k], "E_sec_MPa": E[k] / 1000, "true_E_sec_MPa":
                         (E0_KPA / (1 + abs(ea) / E_REF)) / 1000 if ea else np.nan, "nu": nu[k]})
    with open(outdir / "table1.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    modulus_plot(axials, moduli, outdir / "secant_modulus.png")
    cyl = field.cylinders[0]
    ar = unroll(series.reference, cyl)
    last = len(stages) - 1
    for comp in ("e_axial", "e_radial"):
        unrolled_map(ar[:, 0], ar[:, 1], field[comp][last], outdir / f"map_{comp}_large_strain.png", comp,
                     title=f"stage {last}: axial {100 * stages[last]:.1f} %")
    pcstrain.write_report(outdir, "Triaxial test report")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir", nargs="?", default="triaxial_report_out", type=Path)
    ap.add_argument("--quick", action="store_true", help="five stages instead of ten")
    args = ap.parse_args()
    rows = run(args.outdir, QUICK_STAGES if args.quick else STAGES)
    print(f"{'stage':>5} {'zone':>4} {'applied':>9} {'gauge':>9} {'radial':>9} {'E_sec MPa':>9} {'true':>6} {'nu':>6}")
    for r in rows:
        if r["applied_axial"]:
            print(f"{r['stage']:5d} {r['zone']:>4} {r['applied_axial']:+9.5f} {r['axial_gauge']:+9.5f} {r['radial']:+9.5f} "
                  f"{r['E_sec_MPa']:9.2f} {r['true_E_sec_MPa']:6.2f} {r['nu']:6.3f}")
    print(f"wrote {args.outdir / 'report.html'}, table1.csv, secant_modulus.png and the large-strain maps")


if __name__ == "__main__":
    main()
