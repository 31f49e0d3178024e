"""Camera layout for the best depth resolution (the tyre paper's section 2.1, Eq. 6 and 7).

A symmetric wide-baseline pair looks at a contact patch from opposite sides: each
camera is t/2 to the side of the patch centre, Z above it, panned by phi towards it.
Depth resolution is the change in triangulated depth caused by a disparity error of
``disparity_px``. Two models: the paper's Eq. 6 (Dhond & Aggarwal), and the exact
value measured by triangulating with the rig's own cameras, which is what the
optimiser uses by default (Eq. 6 is reported alongside, as the paper's Table 2 does).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Rig, rig_cameras, symmetric_poses
from pcstrain.errors import InputError
from pcstrain.stereo.triangulate import triangulate


def depth_resolution_eq6(Z: float, t: float, phi: float, f_px: float, x: float = 0.0, disparity: float = 1.0) -> float:
    """Eq. 6: dZ = dd cos^2(phi - beta) (A - B); phi in radians, Z and t in mm, f and x in px."""
    beta = np.arctan((t - Z * x / f_px) / Z)
    A = Z ** 2 / (t * f_px)
    B = (t / f_px) * (1 - Z * x / (t * f_px)) ** 2
    return float(disparity * np.cos(phi - beta) ** 2 * (A - B))


def depth_resolution_measured(t: float, Z: float, phi: float, f_px: float, size=(1280, 1024),
                              point=(0.0, 0.0, 0.0), disparity: float = 1.0) -> float:
    """Depth change (mm) when one camera's pixel moves by ``disparity`` along the baseline direction."""
    left, right = rig_cameras(t, Z, phi, f_px, size)
    P = np.asarray(point, float)[None]
    uvl, uvr = left.project(P), right.project(P)
    rig = Rig({"left": left, "right": right})
    X0, _ = triangulate(rig, [uvl, uvr])
    X1, _ = triangulate(rig, [uvl, uvr + [disparity, 0.0]])
    return float(abs(X1[0, 2] - X0[0, 2]))


@dataclass(frozen=True)
class LayoutConstraints:
    """Geometry of the tyre rig (mm): the patch to see, where cameras may go, focus limits."""

    patch_length: float = 200.0
    patch_width: float = 150.0
    tyre_inner_radius: float = 450.0
    rim_radius: float = 250.0
    min_focus: float = 150.0
    sensor_px: tuple[int, int] = (1280, 1024)
    f_px: float = 1400.0
    clearance: float = 20.0


@dataclass
class Layout:
    baseline_mm: float
    height_mm: float
    pan_deg: float
    depth_resolution_mm: float
    depth_resolution_eq6_mm: float
    distance_mm: float
    success: bool
    message: str

    def table(self) -> list[str]:
        return [f"baseline t        {self.baseline_mm:8.1f} mm", f"camera height Z   {self.height_mm:8.1f} mm",
                f"pan angle phi     {self.pan_deg:8.1f} deg", f"distance to patch {self.distance_mm:8.1f} mm",
                f"depth resolution  {self.depth_resolution_mm:8.4f} mm/px (triangulated)",
                f"                  {self.depth_resolution_eq6_mm:8.4f} mm/px (Eq. 6)"]


def _constraints(c: LayoutConstraints):
    w, h = c.sensor_px
    half_fov_l = np.arctan((w / 2) / c.f_px)
    # Image half-extents in normalised coordinates (x / z, y / z): pixel edges at -0.5 and size - 0.5.
    half = np.array([w / 2, h / 2]) / c.f_px
    corners = np.array([[x, y, 0.0] for x in (-c.patch_length / 2, c.patch_length / 2)
                        for y in (-c.patch_width / 2, c.patch_width / 2)])

    def view(v):
        # Every corner of the patch in both images, each corner at its own depth (a camera panned off the
        # patch centre sees its near corners at wider angles than the centre's distance suggests).
        out = []
        for R, tv in symmetric_poses(*v):
            Xc = corners @ R.T + tv
            z = Xc[:, 2]
            ratio = Xc[:, :2] / np.maximum(z, 1e-6)[:, None]
            out.append(np.concatenate([(half - np.abs(ratio)).ravel(), z - c.clearance]))
        return np.concatenate(out)

    def envelope(v):
        t, Z, _ = v
        # Camera inside the tyre (wheel centre R above the patch), outside the rim.
        d = np.hypot(t / 2, c.tyre_inner_radius - Z)
        return np.array([c.tyre_inner_radius - c.clearance - d, d - c.rim_radius - c.clearance])

    def focus(v):
        t, Z, _ = v
        return np.array([np.hypot(t / 2, Z) - c.min_focus])

    def rim_hidden(v):
        t, Z, phi = v
        # The upper image edge must look below the rim's lowest point (at height R - rim).
        top = phi + half_fov_l
        rim_low = c.tyre_inner_radius - c.rim_radius
        return np.array([np.arctan2(t / 2, max(rim_low - Z, 1e-6)) - top]) if Z < rim_low else np.array([-1.0])

    return [{"type": "ineq", "fun": g} for g in (view, envelope, focus, rim_hidden)]


def optimise_layout(c: LayoutConstraints = LayoutConstraints(), starts: int = 8, cost: str = "triangulation",
                    seed: int = 0) -> Layout:
    """SLSQP from several starting points; the best feasible layout."""
    if cost not in ("triangulation", "eq6"):
        raise InputError(f"cost {cost!r}: choose triangulation or eq6")
    rng = np.random.default_rng(seed)
    size = c.sensor_px

    def objective(v):
        t, Z, phi = v
        if cost == "eq6":
            # Eq. 6 as printed goes negative for baselines wider than the depth: its size is the resolution.
            return abs(depth_resolution_eq6(Z, t, phi, c.f_px))
        return depth_resolution_measured(t, Z, phi, c.f_px, size)

    cons = _constraints(c)
    bounds = [(10.0, 2 * c.tyre_inner_radius), (c.clearance, c.tyre_inner_radius), (0.0, np.radians(80))]
    best = None
    for _ in range(starts):
        x0 = [rng.uniform(50, 1.5 * c.tyre_inner_radius), rng.uniform(50, c.tyre_inner_radius - c.rim_radius),
              rng.uniform(0.1, 1.2)]
        sol = minimize(objective, x0, method="SLSQP", bounds=bounds, constraints=cons,
                       options={"maxiter": 300, "ftol": 1e-10})
        feasible = all(np.all(g["fun"](sol.x) >= -1e-6) for g in cons)
        if feasible and (best is None or sol.fun < best.fun):
            best = sol
    if best is None:
        raise InputError("camera layout: no starting point reached a layout meeting every constraint")
    t, Z, phi = best.x
    return Layout(float(t), float(Z), float(np.degrees(phi)), depth_resolution_measured(t, Z, phi, c.f_px, size),
                  depth_resolution_eq6(Z, t, phi, c.f_px), float(np.hypot(t / 2, Z)), bool(best.success), best.message)


def depth_of_field(N: float, f_mm: float, c_mm: float, s_mm: float) -> float:
    """Eq. 7: DOF ~ 2 N c f^2 s^2 / (f^4 - N^2 c^2 s^2) (inf beyond the hyperfocal distance)."""
    den = f_mm ** 4 - (N * c_mm * s_mm) ** 2
    return float("inf") if den <= 0 else float(2 * N * c_mm * f_mm ** 2 * s_mm ** 2 / den)


def aperture_for_depth_of_field(dof_mm: float, f_mm: float, c_mm: float, s_mm: float) -> float:
    """The f-number N whose Eq. 7 depth of field equals ``dof_mm`` (the widest aperture that keeps it)."""
    if dof_mm <= 0:
        raise InputError("depth of field must be positive")
    return float(f_mm ** 2 * (np.sqrt(s_mm ** 2 + dof_mm ** 2) - s_mm) / (dof_mm * c_mm * s_mm))
