"""The demo: the whole pipeline on data pcstrain renders itself, checked against the truth.

A triaxial cell (water-filled acrylic wall) with a speckled cylindrical specimen is
seen by two cameras. Each camera is calibrated from one image of a dot sheet wrapped
on the cell wall; the specimen is then compressed axially in steps (with Poisson
bulging), every frame is ray-traced through the wall, reconstructed in 3-D with
refraction, and turned into axial, circumferential and radial (hoop) strain, zone
averages and LVDT-like gauge strains over H and H/3 (fixed material sets), a secant
modulus from 0.01 % axial strain up and Poisson's ratio. Every figure printed is
compared with the deformation that rendered the images.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import cv2
import h5py
import numpy as np

from pcstrain.analysis.cylinder import secant_modulus, zone_strains
from pcstrain.analysis.triaxial import modulus_scatter, table1, zone_axial, zone_radial
from pcstrain.analysis.strain import StrainField, surface_strain
from pcstrain.camera.rig import Cell, Rig
from pcstrain.camera.sheet import calibrate_sheet_image, sheet_from_dict
from pcstrain.dic.engine import DICSettings
from pcstrain.dic.roi import roi_mask
from pcstrain.errors import InputError
from pcstrain._atomic import atomic_open, atomic_path, make_folder
from pcstrain.io.calibration import save_rig
from pcstrain.io.images import read_grey
from pcstrain.io.jsonio import write_json
from pcstrain.io.strain_table import write_strain_csv
from pcstrain.io.zone_table import write_table1_csv, write_zones_csv
from pcstrain.mesh.surfaces import unroll
from pcstrain.io.vtk import write_strain_vtk
from pcstrain.render.maps import rendering_available, strain_map, strain_map_series
from pcstrain.render.animation import animate
from pcstrain.render.plots import modulus_plot, quality_map, reprojection_plot, unrolled_map
from pcstrain.pipeline.report import write_report
from pcstrain.pipeline.run import reconstruct_series
from pcstrain.points import PointSeries
from pcstrain.synth.rigs import CELL_SHEET, sheet_images, triaxial_rig
from pcstrain.synth.scenes import CylinderSpecimen, render_specimen, specimen_speckle

CELL = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)
AXIAL_STEPS = (0.0, -0.0001, -0.002, -0.01)
POISSON = 0.3
MODULUS_KPA = 60_000.0
#: Axial strain of the reported nu: where the radial strain (1.5e-3) is far above its noise.
NU_LEVEL = 0.005


def _write_png(path: Path, img: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise InputError(f"{path}: OpenCV could not write this image")


def run_demo(outdir: Path, say: Callable[[str], None] = print) -> dict:
    """Run the main job on embedded synthetic data: calibrate from the cell-wall sheet, reconstruct
    a loaded specimen through the cell, compute strain and zone strains, and write every output.

    Parameters
    ----------
    outdir : Path
        Gets the images, calibration, series, strain tables, figures and report.html.
    say : callable
        Receives a progress line per stage.

    Returns
    -------
    dict
        The measured errors against the known truth (strain, modulus, radius).
    """
    outdir = Path(outdir)
    make_folder(outdir / "images")
    truth = triaxial_rig()
    report: dict = {}

    say("1/4 calibrating both cameras from the dot sheet wrapped on the cell wall ...")
    sheet = sheet_from_dict(CELL_SHEET)
    write_json(CELL_SHEET, outdir / "sheet.json")
    cams = {}
    for name, img in sheet_images(truth, sheet).items():
        path = outdir / "images" / f"sheet_{name}.png"
        _write_png(path, img)
        fit, det = calibrate_sheet_image(sheet, read_grey(path), name=str(path))
        cams[name] = fit.camera
        err = np.linalg.norm(fit.camera.center - truth.cameras[name].center)
        report[f"calibration_{name}"] = {"targets": det.n, "rms_px": fit.rms_px, "centre_error_mm": float(err)}
        say(f"    {name}: {det.n} targets, RMS {fit.rms_px:.4f} px, camera centre within {err:.4f} mm of the truth")
    rig = Rig(cams, rms_px=max(v["rms_px"] for k, v in report.items()), cell=CELL)
    save_rig(rig, outdir / "calibration.json")

    say(f"2/4 ray-tracing {len(AXIAL_STEPS)} frames of axial compression through the cell wall ...")
    specimen = CylinderSpecimen()
    speckle = specimen_speckle(specimen, 0.4, seed=3)
    rng = np.random.default_rng(0)
    frames = []
    for k, ea in enumerate(AXIAL_STEPS):
        state = specimen.deformed(axial=ea, radial=-POISSON * ea)
        paths = []
        for name, cam in truth.cameras.items():
            p = outdir / "images" / f"{name}_{k:02d}.png"
            _write_png(p, render_specimen(cam, state, speckle, CELL, rng=rng))
            paths.append(p)
        frames.append(paths)

    say("3/4 reconstructing the 3-D surface of every frame (stereo DIC, refraction) ...")
    region = roi_mask((1024, 1280), rect=(380, 60, 900, 960))
    series = reconstruct_series(rig, frames, outdir, DICSettings(step=14), region)
    say(f"    {series.n_points} points, {int(series.valid[0].sum())} valid in frame 0")

    say("4/4 strains: CST on the cylinder, zones H and H/3, secant modulus ...")
    field, zones, moduli, axials, figures = zone_figures(series)
    write_strain_csv(field, outdir / "strain.csv")
    stress = -MODULUS_KPA * np.array(AXIAL_STEPS)  # a linear material, compression positive
    with atomic_open(outdir / "stress.csv") as fh:
        fh.write("frame,q_kpa\n" + "".join(f"{k},{q:.6f}\n" for k, q in enumerate(stress)))
    report.update(figures)
    rows, t1 = figures["zones"], figures["table1"]
    worst, worst_r, worst_g = (figures[k] for k in ("max_axial_error", "max_radial_error", "max_gauge_error"))
    write_zones_csv(outdir / "zones.csv", zones, moduli)
    write_table1_csv(outdir / "zones_table1.csv", t1, 1e-4, NU_LEVEL)
    moduli = {k: v[0] for k, v in moduli.items()}

    cyl = field.cylinders[0]
    ar = unroll(series.reference, cyl)
    last = len(AXIAL_STEPS) - 1
    for comp in field.columns:
        unrolled_map(ar[:, 0], ar[:, 1], field[comp][last], outdir / f"map_{comp}.png", comp,
                     title=f"frame {last}: axial {100 * AXIAL_STEPS[last]:.1f} % applied")
    modulus_plot(axials, moduli, outdir / "modulus.png", {k: modulus_scatter(z) for k, z in zones.items()})
    # Every frame drawn with the same colour limits, then animated, so frames compare.
    lim = tuple(np.nanpercentile(field["e_axial"][1:], [1, 99]))
    pngs = []
    for k in range(1, len(AXIAL_STEPS)):
        pngs.append(outdir / "maps" / f"e_axial_{k:02d}.png")
        make_folder(pngs[-1].parent)
        unrolled_map(ar[:, 0], ar[:, 1], field["e_axial"][k], pngs[-1], "e_axial", limits=lim,
                     title=f"frame {k}: axial {100 * AXIAL_STEPS[k]:.1f} % applied")
    animate(pngs, outdir / "e_axial.gif")
    with h5py.File(outdir / "series.h5", "r") as h5:
        pixels = h5["pixels"][last, 0]
    w, h = truth.reference.image_size
    quality_map(pixels[:, 0], pixels[:, 1], series.quality[last], series.valid[last], outdir / "dic_quality.png",
                (w, h), title=f"reference camera, frame {last}", valid0=series.valid[0])
    reprojection_plot(list(cams), [report[f"calibration_{n}"]["rms_px"] for n in cams],
                      outdir / "calibration_reprojection.png", title="sheet calibration, per camera")
    # 3-D map of the deformed surface and a ParaView series of every strain field.
    tri = field.mesh.triangles
    write_strain_vtk(field.positions, tri, {n: field[n] for n in field.names}, outdir)
    if rendering_available():
        look = np.nanmean(field.positions[last], axis=0) - truth.reference.center
        strain_map(field.positions[last], tri, field["e_axial"][last], outdir / "map3d_e_axial.png", "e_axial",
                   view=(look, (0.0, 0.0, 1.0)), title=f"axial strain, frame {last}")
        animate(strain_map_series(field.positions, tri, field["e_axial"], outdir / "maps3d", "e_axial",
                                  view=(look, (0.0, 0.0, 1.0))), outdir / "map3d_e_axial.gif")

    lines = ["# pcstrain demo: triaxial specimen through a water-filled cell", "",
             "| zone | frame | true axial | measured axial | gauge axial | true radial | measured radial | E_sec (MPa) | nu |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['zone']} | {r['frame']} | {r['true_axial']:+.5f} | {r['axial']:+.5f} | {r['axial_gauge']:+.5f} | "
                     f"{r['true_radial']:+.5f} | {r['radial']:+.5f} | {r['E_sec_kPa'] / 1000:.2f} | {r['nu']:.3f} |")
    lines += ["", f"Largest error: axial strain {worst:.2e}, gauge strain {worst_g:.2e}, radial strain {worst_r:.2e} "
              f"(true modulus {MODULUS_KPA / 1000:.0f} MPa, nu {POISSON}). Radial and gauge strains are the zone "
              "fit's (a rigid motion of an axisymmetric stretch fitted to every point of the zone); zones are "
              "fixed material sets.", "",
              f"| zone | E_sec at 0.01 % (MPa) | E_sec scatter (%) | nu at {100 * NU_LEVEL:g} % |", "|---|---|---|---|"]
    lines += [f"| {r['zone']} | {r['E_sec_mpa']:.2f} | {r['E_scatter_pct']:.1f} | {r['nu']:.4f} |" for r in t1]
    lines += ["", "![axial](map_e_axial.png) ![radial](map_e_radial.png) ![modulus](modulus.png)", ""]
    with atomic_open(outdir / "report.md") as fh:
        fh.write("\n".join(lines))
    write_json(report, outdir / "report.json")
    write_report(outdir, "pcstrain demo: triaxial specimen through a water-filled cell")
    for r in rows:
        if r["frame"] == last:
            say(f"    {r['zone']:4s}: axial {r['axial']:+.5f} (true {r['true_axial']:+.5f}), radial {r['radial']:+.5f} "
                f"(true {r['true_radial']:+.5f}), E_sec {r['E_sec_kPa'] / 1000:.1f} MPa, nu {r['nu']:.3f}")
    for r in t1:
        say(f"    {r['zone']:4s}: E_sec at 0.01 % axial {r['E_sec_mpa']:.2f} MPa (true {MODULUS_KPA / 1000:.0f}), "
            f"nu at {100 * NU_LEVEL:g} % {r['nu']:.4f} (true {POISSON})")
    say(f"largest strain error: axial {worst:.1e}, gauge {worst_g:.1e}, radial {worst_r:.1e}")
    say(f"wrote {outdir / 'report.html'} (everything on one page), report.md, strain maps map_*.png, maps/ and "
        f"e_axial.gif, map3d_e_axial.png, modulus.png, dic_quality.png, calibration_reprojection.png, points.csv, "
        f"strain.csv, zones.csv, zones_table1.csv, series.h5, points.pvd and strain.pvd (ParaView) in {outdir}")
    return report


def zone_figures(series: PointSeries) -> tuple[StrainField, dict, dict, dict, dict]:
    """The demo's strain figures of a reconstructed series, each beside the truth that rendered it.

    Returns the cylinder strain field, its zones, E_sec and nu per zone (kPa, per frame), each
    zone's mean axial strain, and the report's figures: ``zones`` (a row per zone and frame),
    ``table1`` (E_sec at 0.01 % and nu at :data:`NU_LEVEL`) and the largest axial, radial and
    gauge strain errors. The radial and gauge strains are the zone fit's (what E_sec and nu use).
    """
    field = surface_strain(series, "cylinder")
    zones = zone_strains(field)
    stress = -MODULUS_KPA * np.array(AXIAL_STEPS)  # a linear material, compression positive
    rows, moduli, axials = [], {}, {}
    for name, z in zones.items():
        E, nu = secant_modulus(stress, zone_axial(z), zone_radial(z))  # the zone's fitted gauge and radial
        moduli[name], axials[name] = (E, nu), z.axial
        for k, ea in enumerate(AXIAL_STEPS):
            rows.append({"zone": name, "frame": k, "true_axial": ea, "axial": float(z.axial[k]),
                         "axial_gauge": float(zone_axial(z)[k]), "radial": float(zone_radial(z)[k]),
                         "true_radial": -POISSON * ea, "E_sec_kPa": float(E[k]), "nu": float(nu[k])})
    figures = {"zones": rows, "table1": table1(zones, stress, 1e-4, NU_LEVEL),
               "max_axial_error": max(abs(r["axial"] - r["true_axial"]) for r in rows),
               "max_radial_error": max(abs(r["radial"] - r["true_radial"]) for r in rows),
               "max_gauge_error": max(abs(r["axial_gauge"] - r["true_axial"]) for r in rows)}
    return field, zones, moduli, axials, figures
