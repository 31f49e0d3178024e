"""The ``pcstrain`` command: parses arguments and calls the public API, nothing more."""
from __future__ import annotations

import gc
import logging
import os
import re
import signal
import sys
from pathlib import Path
from typing import List, Optional

import typer

from pcstrain.choices import Axis, Lens, Measure, Mode, Radial, Reference, Surface, Weighting
from pcstrain import _interrupt
from pcstrain.errors import InputError
from pcstrain._atomic import output_transaction
from pcstrain.io.paths import check_outputs

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  rich_markup_mode=None, help="Stereo DIC to 3-D point clouds to surface strain.")
calibrate_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="Calibrate cameras.")
app.add_typer(calibrate_app, name="calibrate")


_QUIET = {"on": False}

#: Library parameters whose flag is not simply ``--name`` (library errors name parameters in backticks).
_FLAGS = {"rect": "--roi", "k": "--spacing", "n": "--smooth"}


def _as_flags(message: str) -> str:
    """A library error or warning as the command line says it: each `parameter` becomes its flag."""
    return re.sub(r"`([a-z_][a-z0-9_]*)`", lambda m: _FLAGS.get(m[1], "--" + m[1].replace("_", "-")), message)


def _flag_warnings(record: logging.LogRecord) -> bool:
    record.msg, record.args = _as_flags(record.getMessage()), ()
    return True


def _version(value: bool) -> None:
    if value:
        from pcstrain import __version__

        typer.echo(f"pcstrain {__version__}")
        raise typer.Exit()


@app.callback()
def _options(quiet: bool = typer.Option(False, "--quiet", "-q", help="no summary lines or progress bars "
                                                                     "(warnings and errors still go to stderr)"),
             version: bool = typer.Option(False, "--version", is_eager=True, callback=_version,
                                          help="print the version and exit")) -> None:
    _QUIET["on"] = quiet


def _camera_values(items: List[str], value: str = "GLOB", cameras=None, source: Path | None = None) -> dict[str, str]:
    """``--image CAMERA=VALUE`` options to {camera: value}, every one checked before any work.

    With ``cameras``, each must be one of them (``source`` names the calibration they come from).
    """
    out: dict[str, str] = {}
    for item in items:
        name, sep, v = item.partition("=")
        if not sep or not name or not v or (cameras is not None and name not in cameras):
            where = f" with a camera of {source}" if cameras is not None else ""
            raise InputError(f"--image {item!r}: expected CAMERA={value}{where}")
        if name in out:
            raise InputError(f"--image {item!r}: camera {name!r} given twice")
        out[name] = v
    return out


def _given(ctx: typer.Context, *names: str) -> list[str]:
    """The flags among ``names`` (parameter names) that were set on the command line."""
    return ["--" + n.replace("_", "-") for n in names
            if getattr(ctx.get_parameter_source(n), "name", "DEFAULT") not in ("DEFAULT", "DEFAULT_MAP")]


def _say(msg: str) -> None:
    if not _QUIET["on"]:
        typer.echo(msg)


def _parse_size(text: Optional[str]) -> Optional[tuple[int, int]]:
    if text is None:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--image-size {text!r}: expected WIDTHxHEIGHT, e.g. 1280x1024") from None
    return w, h


def _progress(total: int, unit: str):
    """A progress bar on stderr when it is a terminal (silent in pipes, logs and CI)."""
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, disable=_QUIET["on"] or not sys.stderr.isatty(), leave=False)


def _frame_done(bar):
    """The per-frame callback of a series run: a frame's end is a safe point to raise a signal whose
    first raise was lost (distributed's gc callbacks), then the bar moves on."""
    def done(k: int, n: int) -> None:
        _interrupt.check()
        bar.update(1)

    return done


def _parse_roi(text: Optional[str]) -> Optional[tuple[int, int, int, int]]:
    if text is None:
        return None
    try:
        rect = tuple(int(v) for v in text.split(","))
    except ValueError:
        rect = ()
    if len(rect) != 4:
        raise InputError(f"--roi {text!r}: expected x0,y0,x1,y1")
    return rect


def _contrast_window(n: Optional[int]) -> Optional[int]:
    if n is not None and n < 3:
        raise InputError(f"--contrast-window {n}: must be at least 3 px")
    return n


@calibrate_app.command("stereo")
def calibrate_stereo_cmd(
    board: str = typer.Option(..., help="chessboard:COLS:ROWS:SQUARE_MM, circles:..., acircles:..., "
                                        "charuco:COLS:ROWS:SQUARE_MM:MARKER_MM[:DICT] or markerdots:PITCH_MM:NX:NY"),
    left: str = typer.Option(..., help="glob of the left camera's board images"),
    right: str = typer.Option(..., help="glob of the right camera's board images"),
    output: Path = typer.Option(..., "-o", "--output", help="calibration.json to write"),
    fix_k3: bool = typer.Option(False, help="hold k3 at zero (narrow lenses, few views)"),
    lens: Lens = typer.Option(Lens.standard, help="lens model: standard (Brown k1, k2, p1, p2, k3), rational "
                              "(k1-k6 and thin prism, wide angle) or fisheye"),
    debug_dir: Optional[Path] = typer.Option(None, help="folder for each view with its detected, labelled targets drawn"),
) -> None:
    """Stereo calibration from board images (one bundle adjustment); the world frame is the left camera's."""
    from pcstrain.io.images import expand_glob

    lf, rf = expand_glob(left, "left images"), expand_glob(right, "right images")
    rig, report = _calibrate_board_rig(board, {"left": lf, "right": rf}, output, fix_k3, debug_dir, lens.value)
    _say(f"{output}: stereo RMS {report.rms_px:.4f} px, {len(report.view_names)} views, baseline {rig.baseline():.3f} mm")


@calibrate_app.command("rig")
def calibrate_rig_cmd(
    board: str = typer.Option(..., help="board spec, as for calibrate stereo"),
    image: List[str] = typer.Option(..., help="CAMERA=GLOB, once per camera (the first is the reference); "
                                              "the k-th image of every camera is one view"),
    output: Path = typer.Option(..., "-o", "--output", help="calibration.json to write"),
    fix_k3: bool = typer.Option(False, help="hold k3 at zero (narrow lenses, few views)"),
    debug_dir: Optional[Path] = typer.Option(None, help="folder for each view with its detected, labelled targets drawn"),
    lens: Lens = typer.Option(Lens.standard, help="lens model of every camera, as for calibrate stereo"),
) -> None:
    """Calibrate N cameras jointly from board views not every camera sees (one bundle adjustment)."""
    from pcstrain.io.images import expand_glob

    globs = _camera_values(image)
    if len(globs) < 2:
        raise InputError("calibrate rig needs at least two cameras (--image CAMERA=GLOB twice or more)")
    files = {n: expand_glob(g, f"images for camera {n}") for n, g in globs.items()}
    rig, report = _calibrate_board_rig(board, files, output, fix_k3, debug_dir, lens.value)
    centres = ", ".join(f"{n} ({c.center[0]:.1f}, {c.center[1]:.1f}, {c.center[2]:.1f})" for n, c in rig.cameras.items())
    _say(f"{output}: {len(rig.cameras)} cameras, RMS {report.rms_px:.4f} px, {len(report.view_names)} views; "
         f"centres mm {centres}")


def _camera_flag(name: str, n_cameras: int) -> str:
    """The option that named a camera's images: --left/--right for a pair, --image CAMERA= for a rig."""
    return f"--{name}" if n_cameras == 2 and name in ("left", "right") else f"--image {name}="


def _calibrate_board_rig(board: str, files: dict, output: Path, fix_k3: bool, debug_dir: Optional[Path],
                         lens: str = "standard"):
    """Detect, calibrate and write calibration.json; the per-view lines of the report are printed."""
    import cv2

    from pcstrain.camera.boards import calibrate_rig, parse_board
    from pcstrain.io.calibration import save_rig
    from pcstrain.io.images import pair_frames, read_grey_u8_all

    pair_frames(files)  # refuses different counts (views pair by order), warns of names that disagree
    check_outputs({"-o": output}, {f"{_camera_flag(n, len(files))} {f}": f for n, fs in files.items() for f in fs})
    spec = parse_board(board)
    images = {n: read_grey_u8_all(fs) for n, fs in files.items()}
    names = {n: [f.name for f in fs] for n, fs in files.items()}
    rig, report = calibrate_rig(spec, images, names, flags=cv2.CALIB_FIX_K3 if fix_k3 else 0, debug_dir=debug_dir,
                                lens=lens)
    save_rig(rig, output)
    if debug_dir is not None:
        from pcstrain.render.plots import epipolar_plot, reprojection_plot

        reprojection_plot(report.view_names, report.view_rms_px, debug_dir / "reprojection.png", "reprojection RMS per view")
        if report.epipolar:
            epipolar_plot(report.epipolar, debug_dir / "epipolar.png")
    for line in report.lines()[:-1]:
        _say(line)
    return rig, report


@calibrate_app.command("sheet")
def calibrate_sheet_cmd(
    sheet: Path = typer.Option(..., help="sheet.json describing the printed target sheet"),
    image: List[str] = typer.Option(..., help="CAMERA=IMAGE, once per camera (the first is the reference)"),
    output: Path = typer.Option(..., "-o", "--output", help="calibration.json to write"),
    cell: Optional[str] = typer.Option(None, help="R_INNER,R_OUTER,N_WALL,N_INSIDE of the cell wall"),
) -> None:
    """Calibrate each camera from one image of a target sheet wrapped on the cell wall (DLT + refinement)."""
    from pcstrain.camera.rig import Cell, Rig
    from pcstrain.camera.sheet import calibrate_sheet_image, load_sheet
    from pcstrain.io.calibration import save_rig
    from pcstrain.io.images import read_grey

    check_outputs({"-o": output}, {"--sheet": sheet, **{f"--image {i}": i.partition("=")[2] or None for i in image}})
    spec = load_sheet(sheet)
    cell_block = None
    if cell is not None:
        try:
            r_in, r_out, n_wall, n_in = (float(v) for v in cell.split(","))
        except ValueError:
            raise InputError(f"--cell {cell!r}: expected R_INNER,R_OUTER,N_WALL,N_INSIDE") from None
        cell_block = Cell(r_inner=r_in, r_outer=r_out, n_wall=n_wall, n_inside=n_in)
    views = _camera_values(image, "IMAGE")  # every --image checked before any work
    cameras, worst = {}, 0.0
    for name, path in views.items():
        fit, det = calibrate_sheet_image(spec, read_grey(path), name=path)
        cameras[name] = fit.camera
        worst = max(worst, fit.rms_px)
        c = fit.camera
        left = f" ({det.dropped} more dots found but left unlabelled)" if det.dropped else ""
        _say(f"{name}: {det.n} targets{left}, RMS {fit.rms_px:.4f} px, f = ({c.K[0, 0]:.2f}, {c.K[1, 1]:.2f}) px, "
             f"centre ({c.center[0]:.2f}, {c.center[1]:.2f}, {c.center[2]:.2f}) mm")
    save_rig(Rig(cameras, rms_px=worst, cell=cell_block), output)
    _say(f"{output}: {len(cameras)} cameras, worst RMS {worst:.4f} px" + (", with cell block" if cell_block else ""))


@calibrate_app.command("import")
def calibrate_import_cmd(
    file: Path = typer.Argument(..., help="OpenCV FileStorage YAML/XML, DICe XML or VIC-3D cal.xml"),
    output: Path = typer.Option(..., "-o", "--output", help="calibration.json to write"),
    image_size: Optional[str] = typer.Option(None, help="WIDTHxHEIGHT when the file does not hold it"),
) -> None:
    """Convert another tool's calibration into calibration.json, keeping its world frame."""
    from pcstrain.io.calibration import save_rig
    from pcstrain.io.imports import import_calibration

    check_outputs({"-o": output}, {"FILE": file})
    rig = import_calibration(file, _parse_size(image_size))
    save_rig(rig, output)
    _say(f"{output}: {len(rig.cameras)} cameras from {file}" + (f", baseline {rig.baseline():.3f} mm" if len(rig.cameras) > 1 else ""))


@app.command("dic", help="""2-D subset DIC between two greyscale images.

\b
OUT.csv, one row per subset centre:
  x, y        subset centre in the reference image (px)
  u, v        displacement (px)
  exx, eyy    du/dx, dv/dy
  exy         tensor shear (du/dy + dv/dx)/2, half the engineering shear
  zncc        zero-normalised cross-correlation in [-1, 1]
  valid       1, or 0 for a lost point (its values are empty)
  subset      with --subset-max: the subset size the point was matched with (px)
Strains are the small (linear) strain of each subset's shape function, plain ratios
(0.01 = 1 %).""")
def dic_cmd(
    ref: Path = typer.Argument(..., help="reference image"),
    cur: Path = typer.Argument(..., help="current (deformed) image"),
    output: Path = typer.Option(..., "-o", "--output", help="CSV to write: x,y,u,v,exx,eyy,exy,zncc,valid"),
    subset: int = typer.Option(31, help="subset size in px (odd)"),
    step: int = typer.Option(10, help="grid step in px"),
    roi: Optional[str] = typer.Option(None, help="x0,y0,x1,y1 rectangle, inclusive"),
    order: int = typer.Option(1, help="shape function order: 1 or 2"),
    mask: Optional[Path] = typer.Option(None, help="mask image: non-zero pixels are in the region of interest"),
    zncc_min: float = typer.Option(0.9, help="points correlating worse are invalid"),
    contrast_window: Optional[int] = typer.Option(None, help="local contrast rescaling: min/max over windows of N px "
                                                  "stretched to full range (uneven lighting, tyre paper Fig. 36)"),
    subset_max: Optional[int] = typer.Option(None, "--subset-max", help="failed or weakly textured subsets grow by "
                                             "4 px and are retried up to this size"),
) -> None:
    check_outputs({"-o": output}, {"REF": ref, "CUR": cur, "--mask": mask})
    rect, window = _parse_roi(roi), _contrast_window(contrast_window)
    from pcstrain.pipeline.pair_dic import correlate_files

    result = correlate_files(ref, cur, output, rect=rect, mask=mask, subset=subset, step=step, order=order,
                             zncc_min=zncc_min, contrast_window=window, subset_max=subset_max)
    import numpy as np

    _say(f"{output}: {result.summary()}; median ZNCC {np.nanmedian(result.zncc[result.valid]) if result.valid.any() else float('nan'):.4f}")


@app.command("reconstruct")
def reconstruct_cmd(
    ctx: typer.Context,
    calibration: Path = typer.Option(..., help="calibration.json"),
    left: Optional[str] = typer.Option(None, help="glob of the reference (first) camera's images"),
    right: Optional[str] = typer.Option(None, help="glob of the second camera's images"),
    output: Path = typer.Option(..., "-o", "--output", help="output folder"),
    image: List[str] = typer.Option([], help="CAMERA=GLOB for any further camera in calibration.json"),
    subset: int = typer.Option(31, help="subset size in px (odd)"),
    step: int = typer.Option(10, help="grid step in px"),
    roi: Optional[str] = typer.Option(None, help="x0,y0,x1,y1 in the reference camera's image"),
    mode: Mode = typer.Option(Mode.dic, help="dic (speckle subsets), ptv (target dots by blob centroid) or hybrid "
                                             "(target dots by blob-guided DIC)"),
    reference: Reference = typer.Option(Reference.first, help="first (every frame against frame 0) or previous "
                                        "(dic and hybrid: each camera tracked frame to frame, for large "
                                        "deformation; ids and frame-0 positions as with first, so strain stays "
                                        "relative to frame 0, but each step's matching error adds up: a random "
                                        "walk growing as the square root of the number of frames)"),
    order: int = typer.Option(1, help="shape function order of the reference camera's own matches (matches "
                                      "into the other cameras are always 2nd order)"),
    workers: int = typer.Option(1, help="parallel frames (dask processes)"),
    scheduler: Optional[str] = typer.Option(None, help="address of a dask distributed scheduler"),
    zncc_min: float = typer.Option(0.9, help="points correlating worse are invalid"),
    contrast_window: Optional[int] = typer.Option(None, help="local contrast rescaling over windows of N px"),
    subset_max: Optional[int] = typer.Option(None, "--subset-max", help="failed or weakly textured subsets grow by "
                                             "4 px and are retried up to this size (sizes in series.h5)"),
    pairs: Optional[str] = typer.Option(None, help="A:B,C:D: a 360-degree rig; each stereo pair (its first camera "
                                                   "its reference) reconstructed on its own, images by --image, "
                                                   "one merged points.csv with a pair column"),
) -> None:
    """Calibrated images to a time series of 3-D points (points.csv, series.h5, VTP/PVD, PLY)."""
    from pcstrain.dic.engine import DICSettings
    from pcstrain.dic.roi import roi_mask
    from pcstrain.io.calibration import load_rig
    from pcstrain.io.images import expand_glob, pair_frames
    from pcstrain.camera.rig import Rig
    from pcstrain.pipeline.pairs import parse_pairs, reconstruct_pairs
    from pcstrain.pipeline.run import reconstruct_series

    mode, reference = mode.value, reference.value  # RunSettings checks how they combine
    if workers < 1:
        raise InputError(f"--workers {workers}: must be at least 1")
    unused = (_given(ctx, "subset", "step", "order", "subset_max") if mode != "dic" else []) + \
        (_given(ctx, "workers", "scheduler") if mode != "dic" or reference == "previous" else [])
    if unused:
        raise InputError(f"{unused[0]} does not apply to --mode {mode} --reference {reference} "
                         "(target dots are found by blob, not subsets; tracked frames run in order)")
    rig = load_rig(calibration)
    if len(rig.cameras) < 2:
        raise InputError(f"{calibration}: reconstruction needs at least two cameras")
    if pairs is not None and (left or right):
        raise InputError("--pairs takes every camera's images by --image CAMERA=GLOB, not --left/--right")
    if pairs is None and not (left and right):
        raise _click_module().UsageError("give --left and --right (or --pairs with --image CAMERA=GLOB per camera)",
                                         ctx=ctx)  # a missing option, as before --pairs made them optional
    pair_list = parse_pairs(pairs, rig) if pairs is not None else None
    globs = {rig.names[0]: left, rig.names[1]: right} if pair_list is None else {}
    globs.update(_camera_values(image, cameras=rig.cameras, source=calibration))
    if pair_list is not None:  # only the pairs' cameras, in calibration order
        rig = Rig({n: c for n, c in rig.cameras.items() if any(n in p for p in pair_list)},
                  rms_px=rig.rms_px, cell=rig.cell)
        globs = {n: g for n, g in globs.items() if n in rig.cameras}
    missing = [n for n in rig.names if n not in globs]
    if missing:
        raise InputError(f"camera {missing[0]} of {calibration} has no images (give --image {missing[0]}=GLOB)")
    files = {n: expand_glob(globs[n], f"images for camera {n}") for n in rig.names}
    frames = pair_frames(files)
    check_outputs({}, {"--calibration": calibration, **{f"(an image of camera {n})": f for n, fs in files.items() for f in fs}},
                  files=[output / n for n in ("points.csv", "series.h5", "points.pvd", "settings.json")],
                  owned=[output / "frames"] + [output / f"pair_{i}" for i in range(len(pair_list or []))],
                  folders={"-o": output})
    rect = _parse_roi(roi)
    w, h = rig.reference.image_size
    region = roi_mask((h, w), rect=rect)
    with _progress((len(frames) - 1) * len(pair_list or [0]), "frames") as bar:
        settings = DICSettings(subset=subset, step=step, order=order, zncc_min=zncc_min,
                               contrast_window=_contrast_window(contrast_window), subset_max=subset_max)
        if pair_list is None:
            series = reconstruct_series(rig, frames, output, settings, region,
                                        workers, scheduler, progress=_frame_done(bar), mode=mode,
                                        reference=reference)
        else:
            sizes = [rig.cameras[a].image_size for a, _ in pair_list]  # --roi is in each pair's reference camera
            series, _ = reconstruct_pairs(rig, pair_list, frames, output, settings,
                                          [roi_mask((h, w), rect=rect) for w, h in sizes], workers, scheduler,
                                          progress=_frame_done(bar), mode=mode, reference=reference)
    valid = series.valid.sum(axis=1)
    _say(f"{output / 'points.csv'}: {series.n_frames} frames, {series.n_points} points, "
         f"valid per frame {int(valid.min())}..{int(valid.max())}")


@app.command("strain")
def strain_cmd(
    ctx: typer.Context,
    points: Path = typer.Option(..., help="points.csv (frame,id,X,Y,Z[,zncc,valid]) or a pcstrain .h5 series"),
    surface: Surface = typer.Option(..., help="the surface the points lie on"),
    output: Path = typer.Option(..., "-o", "--output", help="strain.csv to write"),
    spacing: Optional[int] = typer.Option(None, help="triangles from neighbours K spacings away (tyre paper Fig. 38)"),
    measure: Measure = typer.Option(Measure.stretch, help="stretch (U - I), green, log or small"),
    axis: Optional[Axis] = typer.Option(None, help="with --radial axis: radial strain about each frame's fitted "
                                                   "axis (frame, the default) or frame 0's (reference)"),
    normal: Optional[str] = typer.Option(None, help="nx,ny,nz: orientation of the plane normal"),
    weighting: Weighting = typer.Option(Weighting.plain, help="plain or area average of the triangles at a point"),
    radial: Optional[Radial] = typer.Option(None, help="cylinder e_radial estimator: hoop (default; the hoop "
                                                       "stretch, which on a surface of revolution is the change of "
                                                       "radius: no axis fit, immune to rigid motion) or axis (change "
                                                       "of distance to an axis, see --axis; the default once --axis "
                                                       "is given)"),
    smooth: int = typer.Option(1, help="average every point's position over N frames first (N odd; centred, "
                                       "shrinking at the ends so frame 0 stays the reference; lost points stay "
                                       "lost)"),
    maps: bool = typer.Option(False, help="also write OUT_maps/COLUMN_FRAME.png: every strain column of every "
                                          "frame on one colour scale, the cylinder unrolled (the whole "
                                          "circumference of a 360-degree cloud)"),
    workers: int = typer.Option(1, help="parallel chunks of frames (dask processes)"),
    scheduler: Optional[str] = typer.Option(None, help="address of a dask distributed scheduler"),
) -> None:
    """Constant-strain-triangle strains per point and frame, relative to frame 0.

    cylinder columns: e_axial and e_circ are the CST stretches along the axis and the
    circumference; e_radial is the hoop estimator by default (see --radial). From a
    series.h5 of a subset-DIC reconstruction, strain.csv also gets sigma_COLUMN: each
    strain's standard deviation propagated from the points' displacement covariances
    (not with --smooth).
    """
    import numpy as np

    from pcstrain.pipeline.strain import maps_folder, run_strain

    unused = _given(ctx, "normal") if surface == Surface.cylinder else _given(ctx, "axis")
    if unused:
        raise InputError(f"{unused[0]} does not apply to --surface {surface.value}")
    check_outputs({"-o": output}, {"--points": points}, files=[output.parent / f"{output.stem}.pvd"],
                  owned=[output.parent / f"{output.stem}_frames"] + ([maps_folder(output)] if maps else []))
    n = None
    if normal is not None:
        try:
            n = np.array([float(v) for v in normal.split(",")])
            assert n.shape == (3,) and np.linalg.norm(n) > 0
        except (ValueError, AssertionError):
            raise InputError(f"--normal {normal!r}: expected three numbers nx,ny,nz, not all zero") from None
    run = run_strain(points, surface.value, output, measure=measure.value, spacing=spacing, normal=n,
                     axis=axis and axis.value, weighting=weighting.value, radial=radial and radial.value,
                     smooth=smooth, maps=maps, workers=workers, scheduler=scheduler)
    field = run.field
    F, N = field.valid.shape
    means = ", ".join(f"{c} {np.nanmean(field[c][-1]):+.6f}" for c in field.columns)
    lost = int(np.sum(~np.isfinite(field.values[-1, :, 0])))
    _say(f"{output}: {F} frames x {N} points, {len(field.mesh.triangles)} triangles; "
         f"last frame mean {means}; {lost} points without strain there"
         + ("; with sigma columns" if run.sigmas else "") + f"; ParaView series {run.pvd}"
         + (f"; maps in {run.maps}" if run.maps else ""))


@app.command("triaxial")
def triaxial_cmd(
    strain: Path = typer.Option(..., help="a cylinder strain.csv (pcstrain strain --surface cylinder)"),
    output: Path = typer.Option(..., "-o", "--output", help="zones.csv to write"),
    zones: Optional[str] = typer.Option(None, help="NAME=A:B,... height fractions from the lowest reference point "
                                                   "(default H=0:1,H/3=1/3:2/3)"),
    stress: Optional[Path] = typer.Option(None, help="CSV frame,q_kpa: adds E_sec_mpa and nu, OUT_table1.csv and "
                                                     "OUT_modulus.png"),
    global_: Optional[Path] = typer.Option(None, "--global", help="CSV frame,ram_mm[,dvol_mm3] from the apparatus "
                                                                  "(ram compression positive, volume change negative "
                                                                  "when the specimen shrinks): rows zone=global"),
    height: Optional[float] = typer.Option(None, help="specimen height in mm (for --global)"),
    measure: Measure = typer.Option(Measure.stretch, help="the strain measure strain.csv was written with"),
    smooth: int = typer.Option(1, help="average the point strains and positions over N frames first (N odd, "
                                       "centred as in pcstrain strain --smooth)"),
    static: bool = typer.Option(False, help="the series is a static test: write OUT_precision.csv (per zone, "
                                            "point scatter in mm after rigid-motion removal and strain scatter, "
                                            "raw and averaged over --smooth frames, 5 if not given) and "
                                            "OUT_point_precision.csv (per point, mm)"),
    e_at: float = typer.Option(1e-4, help="axial strain of Table 1's E_sec (0.01 %)"),
    nu_at: float = typer.Option(5e-4, help="axial strain of Table 1's nu (0.05 %)"),
) -> None:
    """Zone strains of a cylinder strain.csv (the triaxial paper's analysis).

    Every zone is a fixed set of material points (those with a strain in every frame).
    Columns: e_axial, e_circ and e_radial are zone means of strain.csv's point strains
    (e_radial is whichever estimator strain.csv used: the hoop strain by default);
    e_vol = (1 + e_axial)(1 + e_radial)^2 - 1; e_axial_gauge is the change of the axial
    distance between the centroids of the zone's end bands (5 % of H each), as LVDTs
    read it; e_radial_fit and e_axial_fit come from one least-squares fit of the zone's
    whole displacement field by a rigid motion of an axisymmetric stretch about frame 0's
    axis (the zone-mean radial strain and the change of length between the zone's end
    rings; a rigid shift or tilt gives none, on a 360-degree cloud the radial one is the
    change of diameter), fit_rms_mm its residual; E_sec_mpa = q / -e_axial_fit and
    nu = -e_radial_fit / e_axial_fit (2-3 times less noisy than the means and the band
    gauge; global rows use the apparatus' strains). OUT_table1.csv: E_sec at --e-at and nu at --nu-at with
    E_sec's scatter (the zone's 8 circumferential sectors' spread: a lower bound).
    """
    from pcstrain.pipeline.triaxial import outputs, run_triaxial

    check_outputs({"-o": output}, {"--strain": strain, "--stress": stress, "--global": global_},
                  files=outputs(output, stress is not None, static))
    result = run_triaxial(strain, output, zones=zones, stress=stress, apparatus=global_, height=height,
                          measure=measure.value, smooth=smooth, static=static, e_at=e_at, nu_at=nu_at)
    n_frames = len(next(iter(result.values())).axial)
    last = {k: v.axial[-1] for k, v in result.items()}
    _say(f"{output}: {n_frames} frames, zones " + ", ".join(f"{k} (e_axial {v:+.6f} last frame)" for k, v in last.items()))


@app.command("gauge", help="""Virtual gauges on a strain.csv: strain-window filter, extensometers, point inspectors.

\b
OUTDIR gets, for what is asked:
  strain_window.csv    --window: the strain.csv's rows and columns, strains filtered
  extensometers.csv    --extensometer: frame,gauge,length_mm,strain (+ .png)
  inspect.csv          --inspect: frame,id,dX,dY,dZ then the strain columns (+ .png)
  gauges.json          the window and the gauges, stated""")
def gauge_cmd(
    strain: Path = typer.Option(..., help="strain.csv (frame,id,X,Y,Z then the strain columns)"),
    output: Path = typer.Option(..., "-o", "--output", help="output folder"),
    window: Optional[str] = typer.Option(None, help="gaussian:SIGMA_MM or polynomial:N (N nearest points)"),
    extensometer: List[str] = typer.Option([], help="A:B, two point ids: length change between them"),
    inspect: List[int] = typer.Option([], help="a point id: its displacement and strain over the frames"),
) -> None:
    import numpy as np

    from pcstrain.analysis.gauges import FILTERS, extensometer as gauge_length, inspect_point, strain_window
    from pcstrain.io.gauge_tables import write_gauges
    from pcstrain.io.strain_table import read_strain_csv

    if window is None and not extensometer and not inspect:
        raise InputError("gauge: give --window, --extensometer or --inspect")
    kind = size = None
    if window is not None:
        kind, _, value = window.partition(":")
        try:
            size = float(value)
        except ValueError:
            raise InputError(f"--window {window!r}: expected gaussian:SIGMA_MM or polynomial:N") from None
        if kind not in FILTERS:
            raise InputError(f"--window {window!r}: choose gaussian:SIGMA_MM or polynomial:N")
    pairs = []
    for item in extensometer:
        try:
            a, b = (int(v) for v in item.split(":"))
        except ValueError:
            raise InputError(f"--extensometer {item!r}: expected A:B, two point ids") from None
        pairs.append((a, b))
    check_outputs({}, {"--strain": strain}, folders={"-o": output})
    ids, positions, strains = read_strain_csv(strain)
    names = list(strains)
    values = np.stack([strains[n] for n in names], axis=-1)
    filtered = strain_window(positions[0], values, kind, size) if kind else None
    lengths = {f"{a}:{b}": gauge_length(ids, positions, a, b) for a, b in pairs}
    points = {k: inspect_point(ids, positions, values, k) for k in inspect}
    write_gauges(output, ids, positions, names, filtered, lengths, points)
    _say(f"{output}: " + ", ".join(filter(None, [filtered.description if filtered else "",
                                                  f"{len(lengths)} extensometers" if lengths else "",
                                                  f"{len(points)} points inspected" if points else ""])))


@app.command("contact-patch")
def contact_patch_cmd(
    strain: Path = typer.Option(..., help="strain.csv of a plane surface (frame,id,X,Y,Z,e_xx,e_yy,e_xy)"),
    output: Path = typer.Option(..., "-o", "--output", help="output folder"),
    band: str = typer.Option("-2:2", help="Y0:Y1 lateral band of the sections, mm from the patch centroid"),
    force: Optional[Path] = typer.Option(None, help="CSV frame,force[,deflection_mm]: force correlation and stiffness"),
    smooth: int = typer.Option(5, help="moving-average window along the sections (points)"),
    centre: Optional[str] = typer.Option(None, help="X,Y,Z: the patch centre in the calibration's frame "
                                                    "(default: the reference points' centroid)"),
) -> None:
    """Tyre contact patch: sections along the rolling direction, peaks, maps per load, force correlation."""
    import numpy as np

    from pcstrain.pipeline.contact_patch import FILES, run_contact_patch

    try:
        y0, y1 = (float(v) for v in band.split(":"))
    except ValueError:
        raise InputError(f"--band {band!r}: expected Y0:Y1 with Y0 < Y1 (mm)") from None
    c0 = None
    if centre is not None:
        try:
            c0 = np.array([float(v) for v in centre.split(",")])
            assert c0.shape == (3,) and np.all(np.isfinite(c0))
        except (ValueError, AssertionError):
            raise InputError(f"--centre {centre!r}: expected three numbers X,Y,Z") from None
    check_outputs({}, {"--strain": strain, "--force": force}, folders={"-o": output},
                  files=[output / n for n in FILES], owned=[output / "maps"])
    out = run_contact_patch(strain, output, (y0, y1), force=force, smooth=smooth, centre=c0)
    fit, stiffness = out["force_correlation"], out["vertical_stiffness_per_mm"]
    best = max(fit.items(), key=lambda kv: kv[1]["r2"]) if fit else None
    _say(f"{output}: {out['frames']} frames, sections of {', '.join(out['components'])} in band {y0:g}..{y1:g} mm, "
         f"{out['n_peaks']} peaks"
         + (f"; best force fit {best[0]} R^2 {best[1]['r2']:.4f}" if best else "")
         + (f"; vertical stiffness {stiffness:.4g} per mm" if stiffness is not None else ""))


@app.command("cad-compare")
def cad_compare_cmd(
    ctx: typer.Context,
    points: Path = typer.Option(..., help="measured cloud: PLY, PCD, CSV with X,Y,Z, or points.csv"),
    mesh: Path = typer.Option(..., help="CAD mesh: STL, OBJ or PLY"),
    output: Path = typer.Option(..., "-o", "--output", help="report.json to write"),
    init: Optional[Path] = typer.Option(None, help="4x4 initial transform (cloud to CAD), text"),
    frame: int = typer.Option(0, help="frame of a points.csv to use"),
    robust: bool = typer.Option(True, help="Tukey-weighted ICP (outliers do not pull the fit)"),
) -> None:
    """Register a measured cloud to a CAD mesh (ICP) and report point-to-mesh distances."""
    from pcstrain.cad.compare import compare
    from pcstrain.io.cad_files import read_transform, write_cad_report
    from pcstrain.cad.meshes import load_mesh
    from pcstrain.io.clouds import is_points_series, read_cloud
    from pcstrain.io.vtk import write_scalar_cloud

    vtp = output.with_name(output.stem + "_distances.vtp")
    check_outputs({"-o": output}, {"--points": points, "--mesh": mesh, "--init": init}, files=[vtp])
    if _given(ctx, "frame") and not is_points_series(points):
        raise InputError(f"--frame does not apply to {points} (only a points.csv holds frames)")
    cloud = read_cloud(points, frame)
    cad = load_mesh(mesh)
    T0 = read_transform(init) if init is not None else None
    result = compare(cloud, cad, T0, robust, name=str(points))
    report = result.report
    write_cad_report(report, output)
    write_scalar_cloud(result.aligned, {"distance_mm": result.distances}, vtp)
    for w in report["warnings"]:
        typer.echo(f"pcstrain: warning: {w}", err=True)
    _say(f"{output}: {report['n_points']} points, RMSE {report['rmse_mm']:.4f} mm, p99 {report['p99_mm']:.4f} mm, "
         f"{report['n_inliers']} inliers; distance-coloured cloud {vtp}")


@app.command("report")
def report_cmd(results: Path = typer.Argument(..., help="a results folder (reconstruct, strain, demo or app output)"),
               title: Optional[str] = typer.Option(None, help="page title")) -> None:
    """One self-contained HTML page indexing every figure, table and setting of a results folder."""
    from pcstrain.pipeline.report import write_report

    out = write_report(results, title)
    _say(f"{out}: report of {results}")


@app.command("demo")
def demo_cmd(outdir: Path = typer.Argument(Path("demo_out"), help="folder for the demo's outputs")) -> None:
    """Run the main job on the embedded default data and say where the results are."""
    from pcstrain.pipeline.demo import run_demo

    check_outputs({}, {}, folders={"OUTDIR": outdir})
    run_demo(outdir, say=_say)


def _on_signal(signum, frame) -> None:
    if _interrupt.pending() is not None:
        return  # a repeated signal must not cut short the removal of this run's files
    if "multiprocessing" in sys.modules:  # worker processes (dask) end with the command
        import multiprocessing

        for child in multiprocessing.active_children():
            child.terminate()
    _interrupt.interrupt(signum)  # raised past typer (which would end a non-standalone run with status 0)


def _click_module():
    """The click that typer runs on (recent typer bundles its own copy; older ones use the click package)."""
    return sys.modules[typer.BadParameter.__module__]


def _usage_error(exc, argv: list[str]) -> int:
    """A mistyped command line: the error, the usage line and where help is (exit 2)."""
    if isinstance(exc, getattr(_click_module(), "NoArgsIsHelpError", ())):
        typer.echo(exc.format_message(), err=True)  # no arguments at all: the help, on stderr
        return 2
    ctx = getattr(exc, "ctx", None)
    if ctx is None:  # an error found while splitting the arguments: the (sub)command they name
        command, path = typer.main.get_command(app), ["pcstrain"]
        for word in argv:
            sub = getattr(command, "commands", {}).get(word)
            if sub is None:
                break
            command, path = sub, path + [word]
        ctx = command.make_context(" ".join(path), [], resilient_parsing=True)
    typer.echo(f"pcstrain: error: {exc.format_message()}", err=True)
    typer.echo(ctx.get_usage(), err=True)
    typer.echo(f"Try '{ctx.command_path} --help' for help.", err=True)
    return 2


def main(argv: Optional[list[str]] = None) -> None:
    """Entry point: user errors become one short line and a non-zero exit, never a traceback.

    Usage errors exit 2, bad input 2, internal errors 3, SIGINT 130 and SIGTERM 143; a
    command that does not finish leaves none of its outputs (see ``output_transaction``).
    ``argv`` None: the arguments are the process's own, and the process ends with the command.
    """
    logging.basicConfig(level=logging.WARNING, format="pcstrain: warning: %(message)s")
    for handler in logging.getLogger().handlers:
        handler.addFilter(_flag_warnings)  # the same function object: added once
    clicks = _click_module()
    handlers = {}
    for sig, default in ((signal.SIGINT, signal.default_int_handler), (signal.SIGTERM, signal.SIG_DFL)):
        if signal.getsignal(sig) is default:  # respect an inherited "ignore"
            handlers[sig] = signal.signal(sig, _on_signal)
    _interrupt.clear()
    if argv is None:
        # Nearly every object the start-up makes (numba's, scipy's) lives to the end: collecting the
        # young ones every 700 allocations only walks survivors (measured: 0.1 s CPU of a DIC run).
        gc.set_threshold(5000, *gc.get_threshold()[1:])
    try:
        _QUIET["on"] = False
        try:
            with output_transaction():
                code = app(args=argv, standalone_mode=False, prog_name="pcstrain")
                if isinstance(code, int) and code:
                    raise typer.Exit(code)  # typer's own Ctrl-C and ctx.exit(n): the outputs go too
        except Exception:
            _interrupt.check()  # a failure after a signal whose raise was lost: the signal's doing
            raise
    except InputError as exc:
        typer.echo(f"pcstrain: error: {_as_flags(str(exc))}", err=True)
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except clicks.UsageError as exc:
        sys.exit(_usage_error(exc, list(sys.argv[1:] if argv is None else argv)))
    except clicks.ClickException as exc:
        typer.echo(f"pcstrain: error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code or 2)
    except typer.Abort:
        typer.echo("pcstrain: interrupted", err=True)
        sys.exit(130)
    except (KeyboardInterrupt, _interrupt.Interrupted) as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        typer.echo(f"pcstrain: interrupted by {signal.Signals(signum).name} (nothing of this run is left "
                   "half-written; reconstruct resumes on rerun)", err=True)
        sys.exit(128 + signum)
    except Exception as exc:  # a bug, not a user error: one line unless asked for the traceback
        if os.environ.get("PCSTRAIN_DEBUG"):
            raise
        typer.echo(f"pcstrain: internal error: {type(exc).__name__}: {exc} (set PCSTRAIN_DEBUG=1 for a traceback)", err=True)
        sys.exit(3)
    finally:
        for sig, previous in handlers.items():
            signal.signal(sig, previous)
        _interrupt.clear()  # a later in-process call of the library is not this run's to stop
        if argv is None:
            # The process ends next, and its outputs are committed or removed: the interpreter's
            # final collections need not walk every object of numba, scipy and the run (0.3 s CPU).
            gc.freeze()
