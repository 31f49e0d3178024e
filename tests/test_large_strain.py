"""Large strain through the cell with ``--reference previous``: subset DIC on speckle and the
PTV-guided DIC (hybrid) on target dots, on exactly ray-traced series.

The specimen is compressed about mid-height in steps (nu 0.3 plus a parabolic barrel of
0.3 x the axial strain at mid-height), seen through the water-filled wall by the two
cameras of the triaxial rig cut to a window of its visible arc, noise 1 grey level. On
the dots a fold washes out the membrane round one place from the second half of the
series on: those dots' blobs are lost and the hybrid goes on by DIC alone, flagged per
point (``track_mode``). Every point is checked against the exact position of its
material point; points whose material leaves a camera's image (by more than the match
needs) are the only ones allowed to be lost.
"""
import h5py
import numpy as np
import pytest
from scipy.spatial import cKDTree

from pcstrain.camera.rig import Cell, Rig
from pcstrain.dic.engine import DICSettings
from pcstrain.dic.ptv import DIC_ONLY, PTV_DIC, Targets, find_targets
from pcstrain.io.images import read_grey
from pcstrain.optics.cell import camera_fluid_rays, project_through_cell
from pcstrain.pipeline.run import reconstruct_series
from pcstrain.stereo.targets import match_labels, refine_frame0
from pcstrain.stereo.triangulate import triangulate_pixels
from pcstrain.synth.rigs import triaxial_window_rig
from pcstrain.synth.scenes import (CylinderSpecimen, Wrinkle, large_strain_states, render_states, specimen_dots,
                                   specimen_speckle)

CELL = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)
#: Where the fold is, in material coordinates (mm): seen by both cameras, at mid-height; its width (mm).
FOLD = (37.5 * np.radians(55.0), 80.0)
FOLD_SIGMA = 2.5
#: Dots further than this from the fold's centre (mm) see none of its fade in their subsets.
FOLD_REACH = 3 * FOLD_SIGMA + 4.0


def _write(folder, rig, images):
    import cv2

    folder.mkdir(parents=True)
    frames = []
    for k, per_camera in enumerate(images):
        frames.append([folder / f"{name}_{k}.png" for name in rig.names])
        for path, img in zip(frames[-1], per_camera):
            cv2.imwrite(str(path), img.astype(np.uint8))
    return frames


def _scene(folder, width, height, scale, levels, speckle_mm):
    """Speckle and dot series of one compression path; the fold appears half-way."""
    rig = Rig(triaxial_window_rig(width, height, scale).cameras, cell=CELL)
    cameras = list(rig.cameras.values())
    states = large_strain_states(levels)
    specimen = CylinderSpecimen()
    dots = specimen_dots(specimen)
    folded = Wrinkle(dots, *FOLD, sigma=FOLD_SIGMA)
    half = len(levels) // 2
    frames = {"dic": _write(folder / "speckle", rig, render_states(
                  cameras, CELL, states, specimen_speckle(specimen, speckle_mm, seed=3), seed=1)),
              "hybrid": _write(folder / "dots", rig, render_states(
                  cameras, CELL, states, [dots] * half + [folded] * (len(levels) - half), seed=2))}
    return rig, states, dots, frames


def _run(scene, folder, mode, reference, step, n_frames=None):
    rig, states, dots, frames = scene
    out = folder / f"{mode}_{reference}_{n_frames}"
    states = states[:n_frames]
    series = reconstruct_series(rig, frames[mode][:n_frames], out, DICSettings(step=step), mode=mode,
                                reference=reference)
    # Material coordinates of each point from its frame-0 position (the reference specimen is undeformed).
    X0 = series.positions[0]
    a, Z = states[0].radius * np.arctan2(X0[:, 1], X0[:, 0]), X0[:, 2]
    if mode == "hybrid":
        _, j = cKDTree(dots.centres).query(np.column_stack([a, Z]))
        a, Z = dots.centres[j].T
        margin = find_targets(read_grey(frames[mode][0][0])).pitch_px + 6  # half the hybrid's subset and more
    else:
        margin = DICSettings().half + 6
    truth = np.stack([s.position(a, Z) for s in states])
    # A material point stays in view when every camera sees it, margin px inside its image, in every frame.
    seen = series.valid[0].copy()
    for cam in rig.cameras.values():
        w, h = cam.image_size
        for X in truth:
            uv, ok = project_through_cell(cam, CELL, X)
            seen &= ok & np.all((uv >= margin) & (uv <= [w - 1 - margin, h - 1 - margin]), axis=1)
    with h5py.File(out / "series.h5") as h5:
        track_mode = h5["track_mode"][:] if "track_mode" in h5 else None
    clear = np.hypot(a - FOLD[0], Z - FOLD[1]) > FOLD_REACH if mode == "hybrid" else np.ones(len(a), bool)
    return series, truth, seen, clear, track_mode


def _figures(series, truth, seen, k):
    """Points kept of those in view, the RMS and largest 3-D error of the kept ones (mm) in frame k,
    and the RMS error of their displacement from frame 0 (mm)."""
    ok = series.valid[k] & seen
    err = np.linalg.norm(series.positions[k][ok] - truth[k][ok], axis=1)
    disp = np.linalg.norm((series.positions[k] - series.positions[0])[ok] - (truth[k] - truth[0])[ok], axis=1)
    return ok.sum() / seen.sum(), float(np.sqrt(np.mean(err ** 2))), float(err.max()), float(np.sqrt(np.mean(disp ** 2)))


def _check(scene, folder, mode, step, floor_mm, min_points, compare_first=True):
    """``previous`` keeps >= 90 % of the points in view to the last frame, those clear of the fold
    within ``floor_mm`` (RMS 3-D error, 2x for the worst, and RMS displacement error), with the
    same ids and frame-0 positions as ``first``; a lost point never comes back. ``first`` runs the
    whole series when ``compare_first`` (its figures printed), else only to frame 1."""
    runs = {"previous": _run(scene, folder, mode, "previous", step),
            "first": _run(scene, folder, mode, "first", step, None if compare_first else 2)}
    series, truth, seen, clear, track_mode = runs["previous"]
    first = runs["first"][0]
    assert seen.sum() >= min_points
    np.testing.assert_array_equal(series.ids, first.ids)
    np.testing.assert_array_equal(series.positions[0], first.positions[0])
    for a, b in zip(series.valid, series.valid[1:]):
        assert not np.any(b & ~a)
    for ref, (s, t, v, c, _) in runs.items():
        for name, subset in (("clear of the fold", v & c), ("under the fold", v & ~c)):
            if subset.any():
                rows = [_figures(s, t, subset, k) for k in range(len(t))]
                print(f"\n{mode} {ref}, {subset.sum()} points in view {name}: " + "; ".join(
                    f"frame {k} kept {f[0]:.3f} rms {f[1] * 1e3:.2f} um max {f[2] * 1e3:.2f} um "
                    f"displacement rms {f[3] * 1e3:.2f} um"
                    for k, f in enumerate(rows)))
    assert _figures(series, truth, seen, -1)[0] >= 0.9
    for a, b in zip(first.valid, first.valid[1:]):
        assert not np.any(b & ~a)
    _, rms, worst, disp = _figures(series, truth, seen & clear, -1)
    assert rms <= floor_mm and worst <= 2 * floor_mm and disp <= floor_mm
    return series, track_mode


def _check_fold(series, track_mode):
    """The fold's dots went on by DIC alone, and say so; their positions are kept (not lost)."""
    last = series.valid[-1]
    dic_only = np.any(track_mode[-1] == DIC_ONLY, axis=0) & last
    assert dic_only.sum() >= 1
    assert np.all(track_mode[0][:, series.valid[0]] == PTV_DIC)
    assert np.all(track_mode[-1][:, ~last] == 0)  # lost in the series file too


@pytest.fixture(scope="session")
def small_scene(tmp_path_factory):
    """Coarse 300 x 96 windows (half the pixels' resolution), 0 -> 10 % in three steps."""
    folder = tmp_path_factory.mktemp("large_strain_small")
    return folder, _scene(folder, 300, 96, 0.5, [0.0, -0.1 / 3, -0.2 / 3, -0.1], 0.8)


def test_previous_reference_tracks_10_percent_on_a_small_scene(small_scene):
    folder, scene = small_scene
    _check(scene, folder, "dic", 8, 0.01, 40, compare_first=False)
    series, track_mode = _check(scene, folder, "hybrid", 8, 0.01, 20, compare_first=False)
    _check_fold(series, track_mode)


@pytest.fixture(scope="session")
def full_scene(tmp_path_factory):
    """The 560 x 512 windows, 0 -> 15 % in steps of 2.5 %."""
    folder = tmp_path_factory.mktemp("large_strain_full")
    return folder, _scene(folder, 560, 512, 1.0, list(np.linspace(0.0, -0.15, 7)), 0.4)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["dic", "hybrid"])
def test_previous_reference_tracks_15_percent_through_the_wall(full_scene, mode):
    folder, scene = full_scene
    series, track_mode = _check(scene, folder, mode, 10, 0.01, 60)
    if mode == "hybrid":
        _check_fold(series, track_mode)


def test_hybrid_frame0_rays_meet_at_one_material_point(small_scene):
    """Frame 0 of the hybrid: the other camera's position of each dot is where it sees the material
    point the reference camera's centroid sees (the rays meet on the surface), not its own centroid,
    which perspective and refraction put 0.05 px RMS off it (a 14 um RMS 3-D error); the centroid
    stays where the dot's subset does not fit the image."""
    folder, (rig, states, dots, frames) = small_scene
    images = [read_grey(p) for p in frames["hybrid"][0]]
    found = [find_targets(img) for img in images]
    index = match_labels(rig, found)
    ref, other = (Targets(t.centroids[i], t.labels[i], t.pitch_px) for t, i in zip(found, index))
    pixels = refine_frame0(ref, images[0], other, images[1])
    moved = np.any(pixels != other.centroids, axis=1)
    assert moved.sum() >= 30
    cam0, cam1 = rig.cameras.values()
    rays = camera_fluid_rays(cam0, CELL, ref.centroids)
    material = rays.origins + rays.directions * states[0].intersect(rays.origins, rays.directions)[0][:, None]
    seen1, _ = project_through_cell(cam1, CELL, material)
    errors = {}
    for name, uv in (("refined", pixels), ("centroids", other.centroids)):
        X, _, _, _ = triangulate_pixels(rig, np.stack([ref.centroids, uv]))
        errors[name] = (np.linalg.norm(uv - seen1, axis=1)[moved], np.linalg.norm(X - material, axis=1)[moved])
        print(f"\n{name}: camera 1 off the image of the material point {np.median(errors[name][0]):.4f} px median, "
              f"3-D {np.sqrt(np.mean(errors[name][1] ** 2)) * 1e3:.2f} um RMS")
    px, err = errors["refined"]
    assert np.median(px) <= 0.01 and np.sqrt(np.mean(err ** 2)) <= 0.0025
    np.testing.assert_array_equal(pixels[~moved], other.centroids[~moved])
