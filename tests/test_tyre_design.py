"""Rig design against the tyre paper's Table 2 layout."""
import pytest

from pcstrain.design.layout import LayoutConstraints, depth_resolution_eq6, depth_resolution_measured, optimise_layout

F_PX = 3.5e-3 / 4.8e-6  # the paper's 3.5 mm lens on 4.8 um pixels


def test_papers_layout_and_an_eq6_optimum_are_judged_by_the_size_of_eq6():
    # Table 2: pan 1.0332 rad, baseline 346.8 mm, Z 230.8 mm. There A - B < 0 (t > Z): Eq. 6 as
    # printed gives -0.264 mm/px; triangulating with the layout's own cameras gives +0.282.
    assert depth_resolution_eq6(230.8, 346.8, 1.0332, F_PX) == pytest.approx(-0.2643, abs=1e-3)
    assert depth_resolution_measured(346.8, 230.8, 1.0332, F_PX, (1280, 1024)) == pytest.approx(0.282, abs=2e-3)
    # An optimiser minimising the signed value would run to ever wider baselines; by its size it stops.
    layout = optimise_layout(LayoutConstraints(patch_length=300, patch_width=200, f_px=F_PX), starts=3, cost="eq6")
    assert layout.success
    assert abs(layout.depth_resolution_eq6_mm) <= abs(depth_resolution_eq6(230.8, 346.8, 1.0332, F_PX)) * 1.5
