"""Reference rigs with known cameras: the ground truth behind tests, benchmarks and the demo."""
from __future__ import annotations

import numpy as np

from pcstrain.camera.boards import BoardSpec, object_points
from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Rig, rig_cameras
from pcstrain.camera.sheet import SheetSpec, sheet_from_dict
from pcstrain.synth.boards import board_pattern, board_sheet, look_at_pose, render_plane_views, sheet_pattern
from pcstrain.stereo.triangulate import intersect_rays
from pcstrain.synth.render import CylinderSheet, Plane, render


def look_at(center: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera pose of a camera at ``center`` looking at ``target`` (image y down).

    Parameters
    ----------
    center, target : (3,) ndarray
        mm.
    up : (3,) array-like
        The world direction that appears up in the image.

    Returns
    -------
    R : (3, 3) ndarray
    t : (3,) ndarray
    """
    center = np.asarray(center, float)
    z = np.asarray(target, float) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])
    return R, -R @ center


def stereo_board_rig(width: int = 1024, height: int = 768) -> Rig:
    """A converging stereo pair (baseline 180 mm, 12 degree toe-in), left camera = world frame."""
    ang = np.radians(12.0)
    c_l, c_r = np.array([-90.0, 0, 0]), np.array([90.0, 0, 0])
    Ry = lambda a: np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])  # noqa: E731
    R_l, R_r = Ry(-ang), Ry(ang)
    # Built symmetric about the rig's axis, then re-expressed in the left camera's frame.
    R_rel = R_r @ R_l.T
    t_rel = -R_r @ c_r - R_rel @ (-R_l @ c_l)
    left = Camera(K=[[1400, 0, 515], [0, 1401, 380], [0, 0, 1]], dist=[-0.12, 0.15, 0.0005, -0.0003, 0],
                  image_size=(width, height))
    right = Camera(K=[[1450, 0, 505], [0, 1449, 390], [0, 0, 1]], dist=[-0.10, 0.10, -0.0002, 0.0004, 0],
                   R=R_rel, t=t_rel, image_size=(width, height))
    return Rig({"left": left, "right": right})


def board_views(rig: Rig, spec: BoardSpec, n: int, seed: int = 1, distance: float = 430.0,
                noise: float = 0.5, supersample: int = 3) -> tuple[list[np.ndarray], ...]:
    """Render ``n`` random board poses (tilts up to 35 degrees) into every camera of ``rig``.

    Boards are placed around the point where the cameras' optical axes meet (or
    ``distance`` ahead of the first camera when they do not).

    Parameters
    ----------
    rig : Rig
    spec : BoardSpec
    n : int
    seed : int
    distance : float
        mm.
    noise : float
        Grey-level noise (standard deviation).
    supersample : int

    Returns
    -------
    tuple of list of (H, W) ndarray
        One list of views per camera.
    """
    rng = np.random.default_rng(seed)
    pattern = board_pattern(spec)
    centre = object_points(spec)[:, :2].mean(axis=0)
    middle = np.mean([c.center for c in rig.cameras.values()], axis=0)
    axes = [c.R[2] for c in rig.cameras.values()]
    aim, _ = intersect_rays(np.array([c.center for c in rig.cameras.values()])[:, None],
                            np.array(axes)[:, None])
    aim = aim[0] if np.all(np.isfinite(aim)) else middle + distance * axes[0]
    poses, noises = [], []
    for _ in range(n):  # random draws in the order one render per camera and view would take them
        tilt = (rng.uniform(-35, 35), rng.uniform(-35, 35))
        target = aim + np.array([rng.uniform(-40, 40), rng.uniform(-30, 30), rng.uniform(-50, 50)])
        poses.append(look_at_pose(middle, target, tilt, rng.uniform(-20, 20), centre))
        noises.append([rng.normal(0.0, noise, cam.image_size[::-1]) for cam in rig.cameras.values()])
    # Each camera's rays are undistorted once for all views (~10x less work than a render per view).
    views = []
    for k, cam in enumerate(rig.cameras.values()):
        clean = render_plane_views(cam, poses, pattern, supersample=supersample, dark=30.0, bright=220.0,
                                   background=90.0, sheet=board_sheet(spec))
        views.append([np.clip(np.round(c + noises[v][k]), 0, 255).astype(np.uint8) for v, c in enumerate(clean)])
    return tuple(views)


#: The printed sheet of the demo cell: 5 mm dot grid, two L-shaped groups of 3 mm markers
#: with different leg lengths, so either group alone fixes the labelling.
CELL_SHEET = {
    "kind": "dots", "radius_mm": 80.1, "theta0_deg": -40.0, "z0_mm": 10.0, "pitch_s_mm": 5.0,
    "pitch_z_mm": 5.0, "cols": 50, "rows": 28, "dot_diameter_mm": 1.5,
    "markers": [{"col": 12, "row": 12, "diameter_mm": 3.0}, {"col": 16, "row": 12, "diameter_mm": 3.0},
                {"col": 12, "row": 15, "diameter_mm": 3.0}, {"col": 34, "row": 12, "diameter_mm": 3.0},
                {"col": 37, "row": 12, "diameter_mm": 3.0}, {"col": 34, "row": 17, "diameter_mm": 3.0}],
}


def layout_rig(t: float, Z: float, phi: float, f_px: float, size: tuple[int, int]) -> tuple[Rig, np.ndarray, np.ndarray]:
    """The symmetric layout's pair (see :func:`pcstrain.camera.rig.rig_cameras`) re-expressed in the
    first camera's frame, as calibration.json has it; also the layout-to-camera (R0, t0), so a surface
    placed in the layout's world (patch centre at the origin, Z up) is ``R0 @ X + t0``."""
    left, right = rig_cameras(t, Z, phi, f_px, size)
    R0, t0 = left.R.copy(), left.t.copy()
    for cam in (left, right):
        cam.t = cam.t - cam.R @ R0.T @ t0
        cam.R = cam.R @ R0.T
    return Rig({"left": left, "right": right}), R0, t0


def tyre_rig() -> tuple[Rig, np.ndarray, np.ndarray]:
    """The tyre paper's rig: pan 59 degrees, baseline 350 mm, 230 mm from the patch, 1024 x 768."""
    return layout_rig(350.0, np.sqrt(230.0 ** 2 - 175.0 ** 2), np.radians(59.0), 1800.0, (1024, 768))


def triaxial_rig(width: int = 1280, height: int = 1024, distance: float = 400.0) -> Rig:
    """Two cameras ``distance`` from a cell axis, 60 degrees apart, looking at mid-height (cell frame).

    Parameters
    ----------
    width, height : int
        Image size, px.
    distance : float
        mm.

    Returns
    -------
    Rig
    """
    cams = {}
    for name, az, k1 in (("left", 25.0, -0.08), ("right", 85.0, -0.06)):
        a = np.radians(az)
        R, t = look_at([distance * np.cos(a), distance * np.sin(a), 80.0], [0.0, 0.0, 80.0])
        cams[name] = Camera(K=[[2600, 0, width / 2 - 0.5], [0, 2600, height / 2 - 0.5], [0, 0, 1]],
                            dist=[k1, 0.1, 0, 0, 0], R=R, t=t, image_size=(width, height))
    return Rig(cams)


def triaxial_window_rig(width: int = 560, height: int = 512, scale: float = 1.0) -> Rig:
    """The cameras of :func:`triaxial_rig` cut down to a window about the image centre that holds the
    specimen's visible arc (the principal point moved, so every ray is the full image's): the
    smallest images that show the strain floors, ray-traced in a fraction of the time. ``scale``
    < 1 makes the pixels coarser (focal length and principal point scaled about the image centre)."""
    cams = {}
    for name, cam in triaxial_rig().cameras.items():
        w, h = cam.image_size
        K = cam.K.copy()
        K[:2] *= scale
        x0, y0 = (round(scale * w) - width) // 2, (round(scale * h) - height) // 2
        K[0, 2] -= x0
        K[1, 2] -= y0
        cams[name] = Camera(K=K, dist=cam.dist, R=cam.R, t=cam.t, image_size=(width, height))
    return Rig(cams)


def sheet_images(rig: Rig, spec: SheetSpec | None = None, seed: int = 0, noise: float = 0.5,
                 supersample: int = 4) -> dict[str, np.ndarray]:
    """Each camera's image of the wrapped sheet."""
    spec = spec or sheet_from_dict(CELL_SHEET)
    rng = np.random.default_rng(seed)
    surface = CylinderSheet(spec.radius_mm, np.radians(spec.theta0_deg), spec.z0_mm)
    pattern = sheet_pattern(spec)
    return {name: render(cam, surface, pattern, rng=rng, noise=noise, supersample=supersample)
            for name, cam in rig.cameras.items()}


#: Wide-angle lenses on a 1280 x 1024 sensor at f = 729 px (the tyre paper's 3.5 mm lens on 4.8 um
#: pixels): 86 degrees across, 103 on the diagonal, barrel distortion 10.8 % (rational) and 10.6 %
#: (fisheye) of the radius at the image corners.
WIDE_LENSES = {
    "rational": [-0.03, 0.004, 2e-4, -1e-4, 0.0, 0.05, 0.0, 0.0, 3e-4, 0.0, -2e-4, 0.0],
    "fisheye": [0.30, 0.02, -0.01, 0.002],
}


def wide_angle_camera(model: str = "rational", f_px: float = 729.0, size: tuple[int, int] = (1280, 1024),
                      R=np.eye(3), t=np.zeros(3)) -> Camera:
    """A camera with one of :data:`WIDE_LENSES`, principal point slightly off centre."""
    w, h = size
    return Camera(K=[[f_px, 0, w / 2 - 0.5 + 3.2], [0, f_px * 1.0005, h / 2 - 0.5 - 2.1], [0, 0, 1]],
                  dist=WIDE_LENSES[model], R=R, t=t, image_size=size, model=model)


def wide_angle_stereo_rig(model: str = "rational", baseline: float = 100.0, toe_in_deg: float = 8.0) -> Rig:
    """Two wide-angle cameras ``baseline`` apart along x, the right one turned ``toe_in_deg`` towards
    the left one's axis; the left camera is the world frame."""
    a = np.radians(toe_in_deg)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])  # optical axis (-sin a, 0, cos a)
    return Rig({"left": wide_angle_camera(model),
                "right": wide_angle_camera(model, R=R, t=-R @ np.array([baseline, 0.0, 0.0]))})


def field_board_poses(rig: Rig, spec: BoardSpec, distance: float = 300.0, grid: tuple[int, int] = (3, 3),
                      reach: float = 0.65, seed: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
    """Board poses (R, t) spread over the whole field of the first camera.

    The board centres sit on a ``grid`` of directions spanning the image (out to
    ``reach`` of each half-width) of a camera like the first one placed midway between
    the cameras and looking along their mean axis, ``distance`` ahead along each ray,
    tilted at random up to 30 degrees; a last view faces the rig square-on at the centre.
    """
    rng = np.random.default_rng(seed)
    centre = object_points(spec)[:, :2].mean(axis=0)
    middle = np.mean([c.center for c in rig.cameras.values()], axis=0)
    axis = np.mean([c.R[2] for c in rig.cameras.values()], axis=0)
    R_mid, t_mid = look_at(middle, middle + axis, up=-rig.reference.R[1])
    cam0 = Camera(K=rig.reference.K, dist=rig.reference.dist, R=R_mid, t=t_mid, image_size=rig.reference.image_size,
                  model=rig.reference.model)
    w, h = cam0.image_size
    gx, gy = grid
    uv = [(w / 2 + reach * (w / 2) * fx, h / 2 + reach * (h / 2) * fy)
          for fy in np.linspace(-1, 1, gy) for fx in np.linspace(-1, 1, gx)] + [(w / 2, h / 2)]
    origin, d = cam0.rays(np.array(uv))
    poses = []
    for k, direction in enumerate(d):
        target = origin + direction * (distance / (direction @ axis) * np.linalg.norm(axis))
        tilt = (0.0, 0.0) if k == len(d) - 1 else (rng.uniform(-30, 30), rng.uniform(-30, 30))
        poses.append(look_at_pose(middle, target, tilt, rng.uniform(-15, 15), centre))
    return poses


def field_board_views(rig: Rig, spec: BoardSpec, poses: list[tuple[np.ndarray, np.ndarray]], seed: int = 1,
                      noise: float = 0.5, supersample: int = 2) -> tuple[list[np.ndarray], ...]:
    """Every camera's image of the board at each pose (see :func:`field_board_poses`)."""
    rng = np.random.default_rng(seed)
    pattern = board_pattern(spec)
    views: dict[str, list[np.ndarray]] = {name: [] for name in rig.cameras}
    for R, t in poses:
        sheet = object_points(spec)[:, :2]
        lo, hi = sheet.min(axis=0) - 3 * spec.pitch, sheet.max(axis=0) + 3 * spec.pitch
        a, b = np.meshgrid(np.linspace(lo[0], hi[0], 30), np.linspace(lo[1], hi[1], 30))
        outline = np.column_stack([a.ravel(), b.ravel(), np.zeros(a.size)]) @ R.T + t
        for name, cam in rig.cameras.items():
            uv = cam.project(outline)  # the sheet lies inside this box, so only it is traced
            box = (int(np.nanmin(uv[:, 0])) - 2, int(np.nanmin(uv[:, 1])) - 2,
                   int(np.nanmax(uv[:, 0])) + 3, int(np.nanmax(uv[:, 1])) + 3) if np.isfinite(uv).any() else None
            views[name].append(render(cam, Plane(R, t), pattern, rng=rng, noise=noise, supersample=supersample,
                                      box=box))
    return tuple(views.values())
