"""Triaxial zones: gauge strain and zone means over fixed material points, the radial estimators, smoothing."""
import numpy as np
import pytest

from pcstrain.analysis.cylinder import parse_zones, zone_strains, zone_strains_of
from pcstrain.analysis.strain import surface_strain
from pcstrain.errors import InputError
from pcstrain.series import PointSeries

AXIAL = np.array([0.0, -0.002, -0.004, -0.006, -0.008])


def _compressed(nu=0.3, barrel=0.0, shift=(0.0, 0.0, 0.0)):
    """A 120 degree arc of a cylinder compressed in steps; ``barrel`` adds radial strain largest at mid-height."""
    th, z = np.meshgrid(np.radians(np.arange(-60, 60.1, 4.0)), np.arange(0, 150.1, 3.0))
    th, z = th.ravel(), z.ravel()
    frames = []
    for ea in AXIAL:
        r = 37.5 * (1 - nu * ea - barrel * ea * np.sin(np.pi * z / 150.0) ** 2)
        frames.append(np.column_stack([r * np.cos(th), r * np.sin(th), z * (1 + ea)]) + shift)
    return np.stack(frames), z


def test_gauge_is_the_same_material_points_when_a_point_is_lost():
    pos, z = _compressed()
    lost = np.flatnonzero(z == 150.0)[3]  # one point of the top gauge band, lost in frame 2 only
    valid = np.ones(pos.shape[:2], bool)
    valid[2, lost] = False
    zones = zone_strains(surface_strain(PointSeries.from_arrays(pos, valid=valid), "cylinder"))
    for z_ in zones.values():
        assert np.abs(z_.axial_gauge - AXIAL).max() < 1e-12
        assert np.abs(z_.axial - AXIAL).max() < 1e-9
    assert zones["H"].n_points[0] == zones["H"].n_points[2] == pos.shape[1] - 1


def test_zone_means_do_not_jump_when_a_point_is_lost():
    pos, z = _compressed(barrel=0.5)
    field = surface_strain(PointSeries.from_arrays(pos), "cylinder")
    inside = (z >= 50) & (z <= 100)
    lost = np.flatnonzero(inside)[len(np.flatnonzero(inside)) // 2]
    valid = np.ones(pos.shape[:2], bool)
    valid[2, lost] = False
    holed = zone_strains(surface_strain(PointSeries.from_arrays(pos, valid=valid), "cylinder"))["H/3"]
    # The same material set with every frame intact: only the lost point's neighbours differ, and only in frame 2.
    keep = np.isfinite(field["e_axial"]).all(axis=0)
    keep[lost] = False
    mids = (z >= 50 - 1e-9) & (z <= 100 + 1e-9) & keep
    for got, comp in ((holed.radial, "e_radial"), (holed.axial, "e_axial")):
        want = field[comp][:, mids].mean(axis=1)
        assert np.abs(got - want)[[0, 1, 3, 4]].max() < 1e-12
        # A per-frame mean over whichever points are valid would move frame 2 by about (e_p - mean) / n.
        assert abs(got[2] - want[2]) < 0.1 * abs(field[comp][2, lost] - want[2]) / mids.sum() + 1e-9
    assert holed.radial[-1] > 0.3 * 0.008


def test_hoop_radial_strain_ignores_a_rigid_shift_that_the_reference_axis_reads_as_strain():
    pos, _ = _compressed(shift=(0.0, 0.0, 0.0))
    pos[1:] += [0.5, 0.0, 0.0]  # a rigid shift towards the side the arc faces
    series = PointSeries.from_arrays(pos)
    hoop = zone_strains(surface_strain(series, "cylinder"))["H/3"]
    assert np.abs(hoop.radial + 0.3 * AXIAL).max() < 1e-9
    fixed = zone_strains(surface_strain(series, "cylinder", radial="axis", axis="reference"))["H/3"]
    assert np.abs(fixed.radial + 0.3 * AXIAL)[1:].min() > 0.005
    with pytest.raises(InputError, match="applies to --radial axis"):
        surface_strain(series, "cylinder", axis="reference")


def test_zone_parsing_and_refusals():
    assert parse_zones("H=0:1,mid=1/3:2/3") == {"H": (0.0, 1.0), "mid": (1 / 3, 2 / 3)}
    for bad in ("H=0:1,H=0:0.5", "x=0.5:0.2", "x=0:1.5", "x", "x=a:b", "x=0:1/0"):
        with pytest.raises(InputError, match="--zones"):
            parse_zones(bad)
    pos, _ = _compressed()
    e = np.zeros(pos.shape[:2])
    e[2] = np.nan  # every point lost in one frame: no fixed material set is left
    with pytest.raises(InputError, match="zone H: none of its"):
        zone_strains_of(pos, e, e, e)
