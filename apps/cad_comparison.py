"""CAD accuracy comparison: the same part measured by a narrow and a wide stereo baseline.

A speckled cylinder (r 37.5 mm, the specimen's CAD model) is seen from 400 mm by two
rigs that differ only in their angle between the cameras: 10 degrees (baseline
~70 mm) and 50 degrees (~340 mm). Each reconstruction is registered to the CAD mesh
by ICP and its point-to-mesh distances reported (RMSE, p99, histograms): depth
precision grows with the baseline, which the comparison shows. Built on the public
API only.

    python apps/cad_comparison.py [OUTDIR]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import trimesh

import pcstrain
from pcstrain.dic import roi_mask
from pcstrain.io import write_json
from pcstrain.render import histogram_plot
from pcstrain.synth import CylinderSpecimen, ThroughCell, look_at, render_surface, specimen_speckle

RIGS_DEG = {"narrow (10 deg)": 10.0, "wide (50 deg)": 50.0}


def rig(angle_deg: float, distance: float = 400.0) -> pcstrain.Rig:
    cams = {}
    for name, az in (("left", 55.0 - angle_deg / 2), ("right", 55.0 + angle_deg / 2)):
        a = np.radians(az)
        R, t = look_at([distance * np.cos(a), distance * np.sin(a), 80.0], [0.0, 0.0, 80.0])
        cams[name] = pcstrain.Camera(K=[[2600, 0, 639.5], [0, 2600, 511.5], [0, 0, 1]], R=R, t=t, image_size=(1280, 1024))
    return pcstrain.Rig(cams)


def run(outdir: Path, step: int = 12) -> dict:
    outdir.mkdir(parents=True, exist_ok=True)
    specimen = CylinderSpecimen()
    speckle = specimen_speckle(specimen, 0.4, seed=3)
    cad = trimesh.creation.cylinder(radius=specimen.radius, height=specimen.height, sections=2048)
    cad.apply_translation([0.0, 0.0, specimen.z0 + specimen.height / 2])
    cad.export(outdir / "specimen.stl")
    mesh = pcstrain.load_mesh(outdir / "specimen.stl")
    rng = np.random.default_rng(0)
    reports, hist = {}, {}
    for label, angle in RIGS_DEG.items():
        r = rig(angle)
        images = [render_surface(c, ThroughCell(specimen, None), speckle.evaluate, rng=rng, supersample=2, dark=30.0,
                         bright=220.0, background=15.0).astype(float) for c in r.cameras.values()]
        cv2.imwrite(str(outdir / f"{label.split()[0]}_left.png"), images[0].astype(np.uint8))
        recon = pcstrain.StereoReconstructor(r, images, pcstrain.DICSettings(step=step), roi_mask((1024, 1280), rect=(420, 60, 860, 960)))
        cloud = recon.frame0.points[recon.frame0.valid]
        # The cloud is already in the CAD's frame: ICP only refines (a cylinder leaves its own
        # rotation and sliding free, so no global search is wanted).
        result = pcstrain.compare(cloud, mesh, init=np.eye(4))
        report, d = result.report, result.distances
        reports[label] = report
        hist[label] = (report["histogram"]["edges_mm"], report["histogram"]["counts"])
    histogram_plot(hist, outdir / "cad_error_histograms.png",
                   marks={f"p99 {k.split()[0]}": v["p99_mm"] for k, v in reports.items()})
    write_json(reports, outdir / "cad_comparison.json")
    pcstrain.write_report(outdir, "CAD accuracy: narrow against wide baseline")
    return reports


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir", nargs="?", default="cad_comparison_out", type=Path)
    args = ap.parse_args()
    for label, rep in run(args.outdir).items():
        print(f"{label:16s}: {rep['n_points']} points, RMSE {rep['rmse_mm']:.4f} mm, p99 {rep['p99_mm']:.4f} mm, "
              f"median {rep['p50_mm']:.4f} mm")
    print(f"wrote {args.outdir / 'report.html'}, cad_comparison.json and cad_error_histograms.png")


if __name__ == "__main__":
    main()
