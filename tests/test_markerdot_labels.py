"""Marker-dot labels in very oblique fisheye views: a view hands out no wrong label, it drops or refuses."""
import numpy as np
import pytest

from pcstrain.camera.boards import BoardNotFound, find_board, parse_board, target_points
from pcstrain.synth.boards import look_at_pose, markerdot_pattern, photograph, render_plane_views
from pcstrain.synth.tyre import paper_rig

SPEC = parse_board("markerdots:15:4:3")


@pytest.fixture(scope="module")
def oblique_views():
    """Three of bench_markerdot_fisheye's plate poses seen by the rig's first camera (59 degrees pan) in
    which the grown lattice once labelled patches of dots sheared by 1-4 steps (2x supersampled)."""
    rig, R0, t0 = paper_rig("fisheye")
    cam = list(rig.cameras.values())[0]
    middle = np.mean([c.center for c in rig.cameras.values()], axis=0)
    rng = np.random.default_rng(4)
    poses = [look_at_pose(middle, R0 @ np.array([x, y, z]) + t0, tuple(rng.uniform(-20, 20, 2)),
                          rng.uniform(-30, 30), np.zeros(2))
             for x in (-60.0, 0.0, 60.0) for y in (-60.0, 0.0, 60.0) for z in (0.0, 25.0)]
    poses = [poses[k] for k in (3, 7, 8)]
    pattern = markerdot_pattern(SPEC, (-15, 15, -12, 12), dot_mm=7.5)
    return cam, poses, [photograph(r, rng) for r in render_plane_views(cam, poses, pattern)]


def test_oblique_fisheye_views_hand_out_no_wrong_label(oblique_views):
    cam, poses, images = oblique_views
    labelled = 0
    for (R, t), img in zip(poses, images):
        try:
            det = find_board(SPEC, img)
        except BoardNotFound:
            continue  # refused: nothing handed out
        err = np.linalg.norm(det.image_points - cam.project(target_points(SPEC, det.ids) @ R.T + t), axis=1)
        assert err.max() < 2.0, f"{int((err >= 2.0).sum())} of {len(err)} dots labelled a pitch (> 10 px) off"
        labelled += len(err)
    assert labelled > 500  # dropping the doubtful dots must not drop the views' good ones
