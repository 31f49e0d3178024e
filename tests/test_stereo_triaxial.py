"""Stereo reconstruction through a water-filled acrylic cell, on exactly ray-traced images.

Specimen r 37.5 mm, h 150 mm; wall r 70-80 mm, n 1.49; water n 1.33; two 1280 x 1024
cameras 400 mm from the axis, 60 degrees apart.
"""
import numpy as np
import pytest

from pcstrain.camera.rig import Cell, Rig
from pcstrain.dic.engine import DICSettings
from pcstrain.dic.roi import roi_mask
from pcstrain.optics.cell import (RAY_MISSES_CELL, RAY_OK, camera_fluid_rays, project_through_cell, refract,
                                  trace_into_cell)
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.stereo.triangulate import triangulate_pixels
from pcstrain.synth.rigs import triaxial_rig
from pcstrain.synth.scenes import CylinderSpecimen, render_specimen, specimen_speckle

pytestmark = pytest.mark.slow  # minutes of rendering: `make test-all` runs it, `make test` (CI) does not

CELL = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)


@pytest.fixture(scope="module")
def scene():
    truth = triaxial_rig()
    rig = Rig(truth.cameras, cell=CELL)
    specimen = CylinderSpecimen()
    speckle = specimen_speckle(specimen, 0.4, seed=3)
    rng = np.random.default_rng(0)
    states = {"ref": specimen, "shift": specimen.deformed(shift=(0.2, 0.0, 0.0)),
              "move": specimen.deformed(shift=(0.0, 0.0, 5.0))}
    images = {k: [render_specimen(c, s, speckle, CELL, rng=rng).astype(float) for c in rig.cameras.values()]
              for k, s in states.items()}
    roi = roi_mask((1024, 1280), rect=(380, 40, 900, 980))
    return rig, states, images, roi


@pytest.fixture(scope="module")
def recon(scene):
    rig, _, images, roi = scene
    return StereoReconstructor(rig, images["ref"], DICSettings(step=20), roi)


def test_snell_and_forward_projection_are_consistent():
    cam = triaxial_rig().cameras["left"]
    th = np.radians(np.linspace(20, 90, 40))
    X = np.column_stack([37.5 * np.cos(th), 37.5 * np.sin(th), np.linspace(20, 140, 40)])
    uv, ok = project_through_cell(cam, CELL, X)
    assert ok.all()
    rays = camera_fluid_rays(cam, CELL, uv)
    w = X - rays.origins
    gap = np.linalg.norm(w - np.sum(w * rays.directions, 1, keepdims=True) * rays.directions, axis=1)
    assert gap.max() < 1e-9
    assert np.all(np.linalg.norm(cam.project(X) - uv, axis=1) > 1.0)  # refraction moves the image by pixels


def test_vector_snell_law():
    rng = np.random.default_rng(4)
    n = np.tile([0.0, 0.0, 1.0], (200, 1))
    d = rng.normal(size=(200, 3))
    d[:, 2] = -np.abs(d[:, 2]) - 0.2  # travelling into the surface
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, tir = refract(d, n, 1.0, 1.49)
    sin_i = np.linalg.norm(np.cross(d, n), axis=1)
    sin_t = np.linalg.norm(np.cross(t, n), axis=1)
    assert not tir.any() and np.allclose(1.0 * sin_i, 1.49 * sin_t)
    # In-plane: incident ray, normal and refracted ray are coplanar.
    assert np.allclose(np.einsum("ij,ij->i", np.cross(d, n), t), 0, atol=1e-12)
    # From water to air beyond the critical angle: total internal reflection, flagged.
    grazing = np.array([[np.sin(np.radians(60)), 0.0, -np.cos(np.radians(60))]])
    assert refract(grazing, n[:1], 1.33, 1.0)[1].all()


def test_rays_missing_the_cell_are_flagged():
    cam = triaxial_rig().cameras["left"]
    rays = trace_into_cell(CELL, cam.center, np.array([[0.0, 0.0, 1.0], *cam.rays(np.array([[640.0, 512.0]]))[1]]))
    assert rays.status.tolist() == [RAY_MISSES_CELL, RAY_OK]
    assert np.all(np.isnan(rays.origins[0]))


def test_reference_surface_within_0_01_mm(recon):
    f0 = recon.frame0
    assert f0.valid.sum() > 300
    X = f0.points[f0.valid]
    radial = np.hypot(X[:, 0], X[:, 1]) - 37.5
    assert np.sqrt(np.mean(radial ** 2)) < 0.01


def test_rigid_shift_of_0_2_mm_within_0_002_mm(scene, recon):
    _, _, images, _ = scene
    f1, _ = recon.frame(images["shift"])
    ok = recon.frame0.valid & f1.valid
    d = f1.points[ok] - recon.frame0.points[ok]
    assert ok.sum() > 300
    assert np.sqrt(np.mean(np.sum((d - [0.2, 0.0, 0.0]) ** 2, axis=1))) < 0.002


def test_five_mm_move_within_0_1_percent(scene, recon):
    _, _, images, _ = scene
    f2, _ = recon.frame(images["move"])
    ok = recon.frame0.valid & f2.valid
    assert ok.sum() > 200
    d = f2.points[ok] - recon.frame0.points[ok]
    assert abs(np.mean(np.linalg.norm(d, axis=1)) - 5.0) < 0.005
    assert np.sqrt(np.mean(np.sum((d - [0, 0, 5.0]) ** 2, axis=1))) < 0.005


def test_ignoring_the_cell_costs_millimetres(scene):
    rig, _, images, roi = scene
    naive = StereoReconstructor(Rig(rig.cameras), images["ref"], DICSettings(step=40), roi)
    X = naive.frame0.points[naive.frame0.valid]
    radial = np.hypot(X[:, 0], X[:, 1]) - 37.5
    assert np.sqrt(np.mean(radial ** 2)) > 1.0


def test_reprojection_residual_is_the_pixel_error_through_the_wall():
    rig = Rig(triaxial_rig().cameras, cell=CELL)
    rng = np.random.default_rng(5)
    th = np.radians(rng.uniform(30, 80, 500))
    X = np.column_stack([37.5 * np.cos(th), 37.5 * np.sin(th), rng.uniform(20, 140, 500)])
    pixels = np.stack([project_through_cell(c, CELL, X)[0] for c in rig.cameras.values()])
    exact, _, reproj, ok = triangulate_pixels(rig, pixels)
    assert ok.all() and np.abs(exact - X).max() < 1e-9 and reproj.max() < 1e-4
    noisy = pixels + rng.normal(0, 0.05, pixels.shape)
    Xn, _, reproj, ok = triangulate_pixels(rig, noisy)
    # The closed-form residual equals the one found by projecting the point back through the wall.
    back = np.stack([project_through_cell(c, CELL, Xn)[0] for c in rig.cameras.values()])
    actual = np.sqrt(np.mean(np.sum((back - noisy) ** 2, axis=2), axis=0))
    assert np.allclose(reproj, actual, rtol=0.05, atol=1e-4)
    # Two cameras leave one degree of freedom: E[residual^2] = sigma^2 / 2.
    assert 0.8 < np.sqrt(np.mean(reproj ** 2)) / (0.05 / np.sqrt(2)) < 1.2
