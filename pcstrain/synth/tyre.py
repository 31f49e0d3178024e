"""A tyre's inner liner at its contact patch, seen by the tyre paper's wide-angle rig.

The rig is the paper's Table 2 layout (pan 59.2 degrees, baseline 346.8 mm, cameras
230.8 mm above the patch) with 729 px wide-angle lenses on 1280 x 1024 sensors. The
liner is the tyre's inner circle across the rolling direction X (radius R, lowest
point at the layout's origin, axis along Y), extruded along Y. Under load the road
pushes the bottom up into a flat ``deflection`` above it, blended into the circle
smoothly. The surface is developable, so an in-plane stretch along the rolling
direction is exact: material point (A, B) (A: arc length along the undeflected
profile from its bottom, B: lateral) sits at arc length A (1 + stretch) along the
current profile, lateral B. Its stretch strain is ``stretch`` along the rolling
direction and zero across it, whatever the deflection.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np
from scipy.integrate import cumulative_simpson
from scipy.interpolate import CubicSpline

from pcstrain.camera.boards import BoardSpec, Detection, object_points, parse_board
from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Rig
from pcstrain.synth.render import render
from pcstrain.synth.rigs import layout_rig, wide_angle_camera
from pcstrain.synth.speckle import Speckle

#: The tyre paper's Table 2 layout and its lens (3.5 mm focal length on 4.8 um pixels).
PAPER_PAN_DEG = 59.2
PAPER_BASELINE_MM = 346.8
PAPER_DEPTH_MM = 230.8
PAPER_F_PX = 3.5e-3 / 4.8e-6


def paper_rig(lens: str = "rational") -> tuple[Rig, np.ndarray, np.ndarray]:
    """The tyre paper's rig with wide-angle lenses, in the first camera's frame.

    Parameters
    ----------
    lens : str
        Lens model of both cameras.

    Returns
    -------
    rig : Rig
    R0, t0 : ndarray
        The layout-to-camera transform.
    """
    rig, R0, t0 = layout_rig(PAPER_BASELINE_MM, PAPER_DEPTH_MM, np.radians(PAPER_PAN_DEG), PAPER_F_PX, (1280, 1024))
    for name, cam in rig.cameras.items():
        rig.cameras[name] = wide_angle_camera(lens, PAPER_F_PX, cam.image_size, cam.R, cam.t)
    return rig, R0, t0


def paper_board_detections(rig: Rig, R0: np.ndarray, t0: np.ndarray, noise: float, repeats: int = 1,
                           seed: int = 2) -> tuple[BoardSpec, list, dict[str, list]]:
    """Board views of :func:`paper_rig` for calibrating it: poses and their exact corner projections plus noise.

    An 11 x 8 chessboard (12 mm squares). Each camera's own views (a 4 x 3 grid of poses
    250 mm away, tilted up to 30 degrees) span its field; shared views lie on the patch
    (5 x 5 positions at 0 and 25 mm height, tilted up to 20 degrees). A view is kept for
    the cameras that see the whole board.

    Parameters
    ----------
    rig : Rig
        The two cameras (from :func:`paper_rig`).
    R0, t0 : ndarray
        Its layout-to-camera transform.
    noise : float
        Standard deviation (px) of the Gaussian noise added to each corner coordinate.
    repeats : int
        How many times each pose is taken (with fresh noise).
    seed : int
        Seed of the tilts and the noise.

    Returns
    -------
    spec : BoardSpec
    poses : list of (R, t, list of int)
        Board-to-reference-camera pose and the indices of the cameras that see it.
    detections : dict
        Camera name -> a Detection per pose (None where it does not see the board).
    """
    from pcstrain.synth.boards import look_at_pose
    from pcstrain.synth.rigs import field_board_poses

    spec = parse_board("chessboard:11:8:12")
    obj = object_points(spec)
    rng = np.random.default_rng(seed)
    cams = list(rig.cameras.values())
    w, h = rig.reference.image_size

    def seen(c, R, t):
        uv = c.project(obj @ R.T + t)
        return bool(np.all((uv >= 1) & (uv <= [w - 2, h - 2])))

    middle = np.mean([c.center for c in cams], axis=0)
    poses = []
    for _ in range(repeats):
        for k, c in enumerate(cams):
            poses += [(R, t, [k]) for R, t in field_board_poses(Rig({"c": c}), spec, distance=250.0, reach=0.57,
                                                                grid=(4, 3)) if seen(c, R, t)]
        for x in np.linspace(-60, 60, 5):
            for y in np.linspace(-60, 60, 5):
                for z in (0.0, 25.0):
                    R, t = look_at_pose(middle, R0 @ np.array([x, y, z]) + t0, tuple(rng.uniform(-20, 20, 2)),
                                        rng.uniform(-30, 30), obj[:, :2].mean(axis=0))
                    seers = [k for k, c in enumerate(cams) if seen(c, R, t)]
                    if len(seers) == len(cams):
                        poses.append((R, t, seers))
    dets = {name: [Detection(np.arange(len(obj)), c.project(obj @ R.T + t) + rng.normal(0, noise, (len(obj), 2)))
                   if k in who else None for R, t, who in poses] for k, (name, c) in enumerate(rig.cameras.items())}
    return spec, poses, dets


def paper_board_images(rig: Rig, spec: BoardSpec, poses: list, supersample: int = 6, noise: float = 0.5,
                       seed: int = 3) -> dict[str, list[np.ndarray | None]]:
    """8-bit images of the board views of :func:`paper_board_detections` in every camera that sees them.

    Parameters
    ----------
    rig : Rig
    spec : BoardSpec
    poses : list of (R, t, list of int)
        From :func:`paper_board_detections`.
    supersample : int
        Samples per pixel along each axis (6: close to a sensor's integration over the pixel).
    noise : float
        Grey-level noise (standard deviation) before rounding to 8 bits.
    seed : int

    Returns
    -------
    dict
        Camera name -> an image per pose (None where the camera does not see the whole board).
    """
    from pcstrain.synth.boards import board_pattern, board_sheet, render_plane_views

    rng = np.random.default_rng(seed)
    out = {}
    for k, (name, cam) in enumerate(rig.cameras.items()):
        mine = [v for v, (_, _, who) in enumerate(poses) if k in who]
        clean = render_plane_views(cam, [poses[v][:2] for v in mine], board_pattern(spec), supersample=supersample,
                                   dark=30.0, bright=220.0, background=90.0, sheet=board_sheet(spec))
        out[name] = [None] * len(poses)
        for v, c in zip(mine, clean):
            out[name][v] = np.clip(np.round(c + rng.normal(0, noise, c.shape)), 0, 255).astype(np.uint8)
    return out


@dataclass
class DeflectedLiner:
    """The liner in the camera frame ``X_cam = R0 @ X_layout + t0`` (see the module docstring).

    Parameters
    ----------
    R0, t0 : array_like
        Layout-to-world rotation and translation.
    radius : float
        Inner radius of the tyre at the liner, mm.
    deflection : float
        How far the road pushes the liner's lowest point up, mm (0: round).
    stretch : float
        In-plane stretch strain along the rolling direction.
    blend : float
        Width (mm of height) of the smooth blend between the flat and the circle.
    reach : float
        The profile is tabulated for |X| <= reach, mm.
    displacement : callable, optional
        ``u(A, B)``: a further displacement along the current profile (mm, arc length), so
        the rolling-direction strain is ``stretch + du/dA`` (``|du/dA|`` well below 1).
    """

    R0: np.ndarray
    t0: np.ndarray
    radius: float = 450.0
    deflection: float = 0.0
    stretch: float = 0.0
    blend: float = 3.0
    reach: float = 300.0
    displacement: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    _arc: CubicSpline = field(init=False, repr=False)
    _x_of_arc: CubicSpline = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.R0 = np.asarray(self.R0, float)
        self.t0 = np.asarray(self.t0, float)
        x = np.linspace(-self.reach, self.reach, int(2 * self.reach / 0.02) + 1)
        _, slope = self._profile(x)
        arc = cumulative_simpson(np.sqrt(1 + slope ** 2), x=x, initial=0.0)
        arc -= np.interp(0.0, x, arc)
        self._arc = CubicSpline(x, arc)
        self._x_of_arc = CubicSpline(arc, x)

    def deformed(self, deflection: float, stretch: float = 0.0,
                 displacement: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> "DeflectedLiner":
        return DeflectedLiner(self.R0, self.t0, self.radius, deflection, stretch, self.blend, self.reach, displacement)

    def _arc_of(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        sigma = np.asarray(A, float) * (1 + self.stretch)
        return sigma if self.displacement is None else sigma + self.displacement(A, B)

    def _material_arc(self, sigma: np.ndarray, B: np.ndarray) -> np.ndarray:
        """A whose current arc length is sigma (fixed point: converges as |du/dA| << 1)."""
        A = sigma / (1 + self.stretch)
        if self.displacement is not None:
            for _ in range(8):
                A = (sigma - self.displacement(A, B)) / (1 + self.stretch)
        return A

    def _profile(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height above the undeflected bottom and its slope, at rolling coordinate x."""
        R = self.radius
        root = np.sqrt(np.maximum(R * R - x * x, 1e-9))
        z0, dz0 = R - root, x / root
        if self.deflection <= 0:
            return z0, dz0
        u = (z0 - self.deflection) / self.blend
        # Softplus: the flat where the circle lies below it, the circle above, smooth in between.
        z = self.deflection + self.blend * np.logaddexp(0.0, u)
        return z, dz0 * 0.5 * (1 + np.tanh(u / 2))

    def position(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Current camera-frame positions (N, 3) of material points (A, B)."""
        x = self._x_of_arc(self._arc_of(A, B))
        z, _ = self._profile(x)
        return np.column_stack([x, np.asarray(B, float), z]) @ self.R0.T + self.t0

    def material(self, X: np.ndarray) -> np.ndarray:
        """Material coordinates (N, 2) of current camera-frame points on the liner."""
        q = (np.asarray(X, float) - self.t0) @ self.R0
        return np.column_stack([self._material_arc(self._arc(q[:, 0]), q[:, 1]), q[:, 1]])

    def intersect(self, origin: np.ndarray, d: np.ndarray):
        o = (np.broadcast_to(origin, d.shape) - self.t0) @ self.R0
        v = d @ self.R0
        with np.errstate(divide="ignore", invalid="ignore"):
            # From the height of the lowest point (z = 0, below the surface along a downward ray), Newton
            # on height above the profile: it is concave along the ray, so the iterates approach
            # the first crossing from beyond and never overshoot it.
            s = -o[:, 2] / v[:, 2]
            for _ in range(30):
                q = o + v * s[:, None]
                z, dz = self._profile(q[:, 0])
                step = (q[:, 2] - z) / (v[:, 2] - dz * v[:, 0])
                s = s - step
                if np.nanmax(np.abs(step), initial=0.0) < 1e-10:
                    break
            q = o + v * s[:, None]
        ok = (s > 0) & (np.abs(q[:, 0]) < self.reach) & (v[:, 2] - self._profile(q[:, 0])[1] * v[:, 0] < 0)
        s = np.where(ok, s, np.nan)
        A = self._material_arc(self._arc(np.clip(q[:, 0], -self.reach, self.reach)), q[:, 1])
        return s, np.where(ok, A, np.nan), q[:, 1]


def liner_images(rig: Rig, liner: DeflectedLiner, speckle: Speckle, half: tuple[float, float], *,
                 supersample: int = 2, noise: float = 1.0, rng: np.random.Generator | None = None) -> list[np.ndarray]:
    """Every camera's image of the speckled part |A| <= half[0], |B| <= half[1] of the liner.

    Only the pixels around that part are traced (the rest is background): its outline,
    widened by 2 mm, is projected into each camera to bound them.

    Parameters
    ----------
    rig : Rig
    liner : DeflectedLiner
    speckle : Speckle
    half : (float, float)
        Half extents of the speckled part, mm.
    supersample : int
    noise : float
    rng : numpy.random.Generator, optional

    Returns
    -------
    list of (H, W) ndarray
        One per camera.
    """
    ha, hb = half

    def pattern(A, B):
        inside = (np.abs(A) <= ha) & (np.abs(B) <= hb)
        return np.where(inside, speckle.evaluate(A + ha, B + hb), np.nan)

    A, B = np.meshgrid(np.linspace(-ha - 2, ha + 2, 40), np.linspace(-hb - 2, hb + 2, 40))
    outline = liner.position(A.ravel(), B.ravel())
    out = []
    for cam in rig.cameras.values():
        uv = cam.project(outline)
        box = (int(np.nanmin(uv[:, 0])) - 2, int(np.nanmin(uv[:, 1])) - 2,
               int(np.nanmax(uv[:, 0])) + 3, int(np.nanmax(uv[:, 1])) + 3)
        out.append(render(cam, liner, pattern, supersample=supersample, noise=noise, rng=rng, box=box,
                          background=20.0))
    return out


def liner_roi(camera: Camera, liner: DeflectedLiner, half: tuple[float, float], inset: float) -> np.ndarray:
    """Mask of ``camera``'s pixels that see the speckled part shrunk by ``inset`` mm on every side.

    Parameters
    ----------
    camera : Camera
    liner : DeflectedLiner
    half : (float, float)
        Half extents of the speckled part, mm.
    inset : float
        mm.

    Returns
    -------
    (H, W) bool ndarray
    """
    ha, hb = half[0] - inset, half[1] - inset
    edge = np.linspace(-1, 1, 50)
    A = np.concatenate([edge * ha, np.full(50, ha), -edge * ha, np.full(50, -ha)])
    B = np.concatenate([np.full(50, -hb), edge * hb, np.full(50, hb), -edge * hb])
    uv = camera.project(liner.position(A, B))
    w, h = camera.image_size
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, [np.round(uv).astype(np.int32)], 1)
    return mask.astype(bool)
