"""Exact data (an image compared with itself, a static target series, a cloud that does not move, a cloud given
twice) keeps every point at zero displacement and zero strain, or at its exact strain: no limit scaled by a
statistic of the data may collapse on them."""
import logging

import cv2
import numpy as np
import pandas as pd
import pytest

from pcstrain.analysis.contact_patch import analyse_sections
from pcstrain.analysis.cylinder import zone_strains
from pcstrain.analysis.strain import surface_strain
from pcstrain.camera.model import Camera
from pcstrain.dic.ptv import PTV_DIC, PTV_ONLY, Targets, find_targets, track_targets
from pcstrain.errors import InputError
from pcstrain.points import PointSeries
from pcstrain.stereo.targets import match_labels, reconstruct_targets
from pcstrain.synth.boards import dot_pattern
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import layout_rig
from pcstrain.synth.speckle import Speckle, render_speckle
from test_cli_calibrate import _run


def test_dic_of_an_image_with_itself_keeps_every_point_at_its_base_subset(tmp_path, capsys):
    """Matched with itself, every subset's predicted sigma is rounding (~1e-9 px); scaled by their median,
    the weak-texture limit had grown 71 of 196 subsets of this field."""
    img = render_speckle(Speckle.random(256, 256, seed=4), 256, 256, rng=np.random.default_rng(0))
    cv2.imwrite(str(tmp_path / "ref.png"), np.clip(np.round(img), 0, 255).astype(np.uint8))
    out = tmp_path / "out.csv"
    code, _, err = _run(["dic", str(tmp_path / "ref.png"), str(tmp_path / "ref.png"), "-o", str(out), "--step", "16",
                         "--subset-max", "51"], capsys)
    assert code == 0, err
    df = pd.read_csv(out)
    assert len(df) == 196 and (df.valid == 1).all()
    assert np.abs(df[["u", "v", "exx", "eyy", "exy"]].to_numpy()).max() < 1e-9
    assert (df.subset == 31).all()


@pytest.fixture(scope="module")
def dot_image():
    """12 x 9 target dots, noise-free."""
    cam = Camera(K=[[2000, 0, 319.5], [0, 2000, 239.5], [0, 0, 1]], image_size=(640, 480))
    j, i = np.mgrid[0:9, 0:12]
    cent = np.column_stack([i.ravel() * 3.0, j.ravel() * 3.0])
    return render(cam, Plane(np.eye(3), np.array([0.0, 0.0, 400.0])),
                  dot_pattern(cent - cent.mean(axis=0), np.full(len(cent), 1.2), (-40, -30), (40, 30)),
                  rng=np.random.default_rng(0), noise=0.0).astype(float)


@pytest.mark.parametrize("refine,reference", [(True, "first"), (True, "previous"), (False, "first")])
def test_a_static_target_series_keeps_every_target_where_it_was(dot_image, refine, reference):
    """Frames identical to frame 0 (a static start, a copied file): every target tracked, not moved."""
    img = dot_image
    targets = find_targets(img)
    assert len(targets.centroids) == 12 * 9
    res = track_targets([img, img.copy(), img.copy()], targets, refine=refine, reference=reference)
    for frame in res[1:]:
        assert np.all(frame.mode == (PTV_DIC if refine else PTV_ONLY))
        np.testing.assert_allclose(frame.positions, targets.centroids, atol=1e-9)


def test_a_static_stereo_target_series_keeps_every_dot_where_it_was():
    """The triaxial path (dots matched by label between two cameras, tracked in each, triangulated) on
    frames identical to frame 0: every dot of frame 0 in every frame, at frame 0's place."""
    rig, R0, t0 = layout_rig(350.0, np.sqrt(230.0 ** 2 - 175.0 ** 2), np.radians(59.0), 1400.0, (480, 360))
    j, i = np.mgrid[0:10, 0:12]
    cent = np.column_stack([i.ravel() * 4.0, j.ravel() * 4.0]) - (22.0, 18.0)
    pattern = dot_pattern(cent, np.full(len(cent), 1.6), (-30, -25), (30, 25))
    rng = np.random.default_rng(0)
    images = [render(cam, Plane(R0, t0), pattern, rng=rng, noise=1.0, supersample=2).astype(float)
              for cam in rig.cameras.values()]
    for refine in (True, False):
        frames = reconstruct_targets(rig, [[img, img.copy(), img.copy()] for img in images], images, refine=refine)
        assert frames[0].valid.sum() >= 24
        for frame in frames[1:]:
            np.testing.assert_array_equal(frame.valid, frames[0].valid)
            np.testing.assert_allclose(frame.points[frame.valid], frames[0].points[frame.valid], atol=1e-5)


def _plate() -> np.ndarray:
    j, i = np.mgrid[0:15, 0:20]
    return np.column_stack([i.ravel() * 2.0, j.ravel() * 2.0, np.full(i.size, 300.0)])


def _static(points: np.ndarray, frames: int = 4) -> PointSeries:
    n = len(points)
    return PointSeries(np.arange(n), np.repeat(points[None], frames, axis=0), np.ones((frames, n), bool),
                       np.ones((frames, n)))


@pytest.mark.parametrize("measure", ["stretch", "green", "log", "small"])
def test_a_flat_cloud_that_does_not_move_has_zero_strain_everywhere(measure, caplog):
    with caplog.at_level(logging.WARNING):
        field = surface_strain(_static(_plate()), "plane", measure)
    assert not np.isnan(field.values).any()
    assert np.abs(field.values).max() < 1e-12
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_a_cylinder_that_does_not_move_has_zero_zone_strains_and_no_warning(caplog):
    th, z = np.meshgrid(np.linspace(-1.2, 1.2, 30), np.linspace(0.0, 100.0, 25))
    cyl = np.column_stack([50 * np.sin(th.ravel()), 300 - 50 * np.cos(th.ravel()), z.ravel()])
    with caplog.at_level(logging.WARNING):
        field = surface_strain(_static(cyl, 5), "cylinder")
        zones = zone_strains(field)
    assert not np.isnan(field.values).any() and np.abs(field.values).max() < 1e-12
    for zone in zones.values():
        for series in (zone.axial, zone.axial_fit, zone.radial_fit):
            assert np.abs(series).max() < 1e-12
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_contact_patch_sections_of_a_frame_without_strain_have_no_peaks():
    """Strain of rounding size only (a frame identical to the reference): its noise estimate is zero,
    and the prominence floor keeps the ripples from being reported as peaks."""
    j, i = np.mgrid[0:12, 0:40]
    coords = np.column_stack([i.ravel() * 2.0 - 40.0, j.ravel() * 2.0 - 12.0])
    strain = np.zeros((3, len(coords)))
    strain[1:] = np.where(i.ravel() % 6 == 0, 2e-17, 0.0)  # a rounding pattern along the section
    out = analyse_sections(coords, strain, (-3.0, 3.0), "e_xx")
    assert out.peaks == [[], [], []]
    assert np.abs(out.at_origin).max() < 1e-15 and np.abs(out.peak_value).max() < 1e-15


def test_five_targets_per_camera_are_refused_by_the_stereo_match_saying_why():
    """PTV labels five targets, but a match between cameras by label takes twelve pairs: the refusal says so."""
    rig, R0, t0 = layout_rig(350.0, np.sqrt(230.0 ** 2 - 175.0 ** 2), np.radians(59.0), 1400.0, (480, 360))
    labels = np.array([(0, 0), (1, 0), (2, 0), (0, 1), (1, 1)])
    X = (np.column_stack([labels * 4.0, np.zeros(5)]) @ R0.T) + t0
    targets = [Targets(cam.project(X), labels, 10.0) for cam in rig.cameras.values()]
    with pytest.raises(InputError, match="camera right: its 5 labelled dots pair with at most 5 of camera left's 5; "
                                         "a match by label takes 12"):
        match_labels(rig, targets)


def test_a_cloud_given_twice_is_meshed_at_its_distinct_places(caplog):
    """Every point listed twice (a cloud joined with itself): the median nearest-neighbour spacing that
    sets the longest edge is zero over all points, and every triangle had been cut as a gap."""
    plate = _plate()
    twice = np.concatenate([plate, plate])
    positions = np.stack([twice, twice * [1.01, 1.0, 1.0]])
    n = len(twice)
    with caplog.at_level(logging.WARNING, logger="pcstrain"):
        field = surface_strain(PointSeries(np.arange(n), positions, np.ones((2, n), bool), np.ones((2, n))), "plane")
    strained = np.isfinite(field["e_xx"][1])
    assert strained.sum() == len(plate)  # one copy of each place; the other has no triangle, so no strain
    assert f"{len(plate)} points lie exactly where another one does and get no strain" in caplog.text
    np.testing.assert_allclose(field["e_xx"][1][strained], 0.01, atol=1e-12)


def test_speckle_rating_names_an_axis_without_texture_and_a_constant_image():
    """Stripes along x have no gradient along y: the rating said a noise floor of ~1e14 px as if a number,
    and a constant image divided by zero."""
    from pcstrain.dic.speckle_quality import assess_speckle

    x = np.arange(256.0)
    stripes = np.tile(128 + 60 * np.sin(2 * np.pi * x / 7.0), (256, 1))
    rep = assess_speckle(stripes)
    assert "no usable texture along y" in rep.verdict and "along x" not in rep.verdict
    with np.errstate(all="raise"):
        flat = assess_speckle(np.full((128, 128), 90.0))
    assert "no usable texture along x and y" in flat.verdict and np.isnan(flat.speckle_size_px)
    good = assess_speckle(render_speckle(Speckle.random(256, 256, radius=2.0, seed=1), 256, 256))
    assert "texture" not in good.verdict and good.noise_floor_px < 0.01
