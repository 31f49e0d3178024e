"""Ground-truth scenes for stereo reconstruction: speckled specimens seen through a cell or
by a wide-baseline pair, deformed by known fields, rendered by exact ray tracing.

Material coordinates of the cylinder specimen: a = R0 * theta (arc length at the
undeformed radius, counter-clockwise seen from +Z) and Z (height). Its deformation
is uniform axial strain, radial strain (uniform plus a parabolic barrel, zero at the
ends) and a rigid translation, so every material point's current position is known
exactly.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Cell
from pcstrain.optics.cell import cylinder_hit, trace_into_cell
from pcstrain.synth.render import render
from pcstrain.synth.speckle import Speckle


@dataclass
class CylinderSpecimen:
    """A speckled circular cylinder (axis Z through the origin), uniformly strained and shifted.

    Parameters
    ----------
    radius, height, z0 : float
        mm; the specimen spans z0 .. z0 + height.
    axial, radial : float
        Uniform strains (stretch) applied.
    shift : (3,) ndarray
        Rigid shift, mm.
    barrel : float
        Extra radial strain at mid-height (parabolic).
    """

    radius: float = 37.5
    height: float = 150.0
    z0: float = 5.0
    axial: float = 0.0
    radial: float = 0.0
    shift: np.ndarray = field(default_factory=lambda: np.zeros(3))
    barrel: float = 0.0

    def deformed(self, axial: float = 0.0, radial: float = 0.0, shift=(0.0, 0.0, 0.0),
                 barrel: float = 0.0) -> "CylinderSpecimen":
        return CylinderSpecimen(self.radius, self.height, self.z0, axial, radial, np.asarray(shift, float), barrel)

    def radial_strain(self, Z: np.ndarray) -> np.ndarray:
        """Radial strain of the material ring at height Z: uniform part plus the barrel."""
        xi = 2.0 * (np.asarray(Z, float) - self.z0) / self.height - 1.0
        return self.radial + self.barrel * (1.0 - xi * xi)

    def position(self, a: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """Current 3-D position of material points (a, Z)."""
        th = np.asarray(a, float) / self.radius
        r = self.radius * (1 + self.radial_strain(Z))
        return np.column_stack([r * np.cos(th), r * np.sin(th), self.z0 + (np.asarray(Z) - self.z0) * (1 + self.axial)]) + self.shift

    def intersect(self, origin: np.ndarray, d: np.ndarray):
        o = np.broadcast_to(origin, d.shape) - self.shift
        s = cylinder_hit(o, d, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), self.radius * (1 + self.radial + self.barrel))
        s = np.where(s > 0, s, np.nan)
        if self.barrel:
            # A surface of revolution: Newton on rho(s) - r(Z(s)) from the widest ring's hit.
            for _ in range(8):
                P = o + d * s[:, None]
                rho = np.hypot(P[:, 0], P[:, 1])
                Z = self.z0 + (P[:, 2] - self.z0) / (1 + self.axial)
                xi = 2.0 * (Z - self.z0) / self.height - 1.0
                g = rho - self.radius * (1 + self.radial_strain(Z))
                dg = (P[:, 0] * d[:, 0] + P[:, 1] * d[:, 1]) / rho \
                    + self.radius * self.barrel * 2 * xi * (2.0 / self.height) * d[:, 2] / (1 + self.axial)
                s = s - g / dg
        P = o + d * s[:, None]
        a = self.radius * np.arctan2(P[:, 1], P[:, 0])
        Z = self.z0 + (P[:, 2] - self.z0) / (1 + self.axial)
        s = np.where((Z >= self.z0) & (Z <= self.z0 + self.height), s, np.nan)
        return s, a, Z


@dataclass
class ThroughCell:
    """A surface seen through the cell wall: camera rays are refracted before they meet it.

    Parameters
    ----------
    surface : CylinderSpecimen
    cell : Cell or None
        None: straight rays.
    """

    surface: CylinderSpecimen
    cell: Cell | None

    def intersect(self, origin: np.ndarray, d: np.ndarray):
        if self.cell is None:
            return self.surface.intersect(origin, d)
        rays = trace_into_cell(self.cell, origin, d)
        return self.surface.intersect(rays.origins, rays.directions)


@dataclass
class Wrinkle:
    """A pattern washed out towards white in a fold of the membrane: the contrast falls to
    ``1 - depth`` at material point (a0, z0) over a Gaussian of ``sigma`` mm (too faint to
    threshold a dot there, still textured enough to correlate)."""

    pattern: Speckle
    a0: float
    z0: float
    sigma: float = 4.0
    depth: float = 0.8

    def evaluate(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        contrast = 1.0 - self.depth * np.exp(-((a - self.a0) ** 2 + (b - self.z0) ** 2) / (2 * self.sigma ** 2))
        return 1.0 - contrast * (1.0 - self.pattern.evaluate(a, b))


def render_specimen(camera: Camera, specimen: CylinderSpecimen, speckle: Speckle | Wrinkle, cell: Cell | None, *,
                    supersample: int = 2, noise: float = 1.0, rng: np.random.Generator | None = None) -> np.ndarray:
    """One camera's image of the specimen through the cell.

    Parameters
    ----------
    camera : Camera
    specimen : CylinderSpecimen
    speckle : Speckle or Wrinkle
        The pattern over the specimen's material coordinates.
    cell : Cell or None
    supersample : int
    noise : float
        Grey-level noise (standard deviation).
    rng : numpy.random.Generator, optional

    Returns
    -------
    (H, W) ndarray
        8-bit grey levels.
    """
    return render(camera, ThroughCell(specimen, cell), speckle.evaluate, supersample=supersample, noise=noise,
                  dark=30.0, bright=220.0, background=15.0, rng=rng)


def specimen_dots(specimen: CylinderSpecimen, pitch_mm: float = 4.0, diameter_mm: float = 1.5) -> Speckle:
    """A membrane of dark target dots on a square grid over (a, Z), ``pitch_mm`` apart."""
    half = np.pi * specimen.radius
    a = np.arange(-half + pitch_mm / 2, half, pitch_mm)
    Z = np.arange(specimen.z0 + pitch_mm / 2, specimen.z0 + specimen.height, pitch_mm)
    A, ZZ = np.meshgrid(a, Z)
    return Speckle.from_centres(np.column_stack([A.ravel(), ZZ.ravel()]), diameter_mm / 2)


def specimen_speckle(specimen: CylinderSpecimen, size_mm: float = 0.25, seed: int = 0) -> Speckle:
    """Speckle over the specimen's unrolled surface (a, Z).

    Parameters
    ----------
    specimen : CylinderSpecimen
    size_mm : float
        Blob size.
    seed : int

    Returns
    -------
    Speckle
    """
    circumference = 2 * np.pi * specimen.radius
    sp = Speckle.random(circumference, specimen.height + 2 * specimen.z0, radius=size_mm / 2, density=0.5, seed=seed)
    sp.centres[:, 0] -= circumference / 2  # a in [-pi R, pi R]
    return Speckle.from_centres(sp.centres, sp.radius)


@dataclass
class CurvedPatch:
    """A gently curved patch (a tyre's inner liner), stretched in its plane and bulged out of it.

    Material point (a, b) sits at ``R @ [a (1 + stretch), b, w(a, b)] + t``, with
    w = curvature (a - a0)^2 / 2 + bulge exp(-((a - a0)^2 + (b - b0)^2) / (2 sigma^2)):
    a cylinder-like curvature along a, and an out-of-plane bulge at (a0, b0).
    """

    R: np.ndarray
    t: np.ndarray
    a0: float
    b0: float
    curvature: float = 1.0 / 300.0
    stretch: float = 0.0
    bulge: float = 0.0
    sigma: float = 15.0

    def deformed(self, stretch: float = 0.0, bulge: float = 0.0) -> "CurvedPatch":
        return CurvedPatch(self.R, self.t, self.a0, self.b0, self.curvature, stretch, bulge, self.sigma)

    def _w(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Height and its derivatives along a and b."""
        da, db = a - self.a0, b - self.b0
        g = self.bulge * np.exp(-(da * da + db * db) / (2 * self.sigma ** 2))
        return (0.5 * self.curvature * da * da + g, self.curvature * da - g * da / self.sigma ** 2,
                -g * db / self.sigma ** 2)

    def position(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        w, _, _ = self._w(np.asarray(a, float), np.asarray(b, float))
        local = np.column_stack([np.asarray(a) * (1 + self.stretch), b, w])
        return local @ np.asarray(self.R, float).T + self.t

    def intersect(self, origin: np.ndarray, d: np.ndarray):
        R = np.asarray(self.R, float)
        o = (np.broadcast_to(origin, d.shape) - self.t) @ R  # in the patch's frame
        v = d @ R
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -o[:, 2] / v[:, 2]  # the flat plane first, then Newton onto the surface
            for _ in range(12):
                q = o + v * s[:, None]
                a, b = q[:, 0] / (1 + self.stretch), q[:, 1]
                w, wa, wb = self._w(a, b)
                g = q[:, 2] - w
                dg = v[:, 2] - wa * v[:, 0] / (1 + self.stretch) - wb * v[:, 1]
                s = s - g / dg
        q = o + v * s[:, None]
        s = np.where(s > 0, s, np.nan)
        return s, q[:, 0] / (1 + self.stretch), q[:, 1]


def compressed_cell_images(cameras: list[Camera], cell: Cell, axial: list[float], nu: float = 0.3,
                           shift=(0.0, 0.0, 0.0), barrel: float = 0.0, seed: int = 0,
                           noise: float = 1.0) -> list[list[np.ndarray]]:
    """Images (one list per state, one float image per camera) of the speckled specimen of
    :class:`CylinderSpecimen` compressed to each axial strain (compression negative) with
    radial strain ``-nu * axial``; every state but an unstrained one is also moved by ``shift``."""
    specimen = CylinderSpecimen()
    states = [specimen.deformed(axial=ea, radial=-nu * ea, shift=shift if ea else (0.0, 0.0, 0.0),
                                barrel=barrel * abs(ea)) for ea in axial]
    return render_states(cameras, cell, states, specimen_speckle(specimen, 0.4, seed=3), seed, noise)


def render_states(cameras: list[Camera], cell: Cell | None, states: list[CylinderSpecimen],
                  patterns: Speckle | Wrinkle | list, seed: int = 0, noise: float = 1.0,
                  supersample: int = 2) -> list[list[np.ndarray]]:
    """Every camera's image of each specimen state, ray-traced through the cell.

    Parameters
    ----------
    cameras : list of Camera
    cell : Cell or None
    states : list of CylinderSpecimen
    patterns : Speckle, Wrinkle or list of them
        One pattern for every state, or one per state.
    seed : int
        Seed of the grey-level noise.
    noise : float
        Its standard deviation.
    supersample : int

    Returns
    -------
    list of list of (H, W) ndarray
        One list per state, one float image per camera.
    """
    rng = np.random.default_rng(seed)
    patterns = patterns if isinstance(patterns, list) else [patterns] * len(states)
    return [[render_specimen(c, state, pattern, cell, rng=rng, noise=noise, supersample=supersample).astype(float)
             for c in cameras] for state, pattern in zip(states, patterns)]


def large_strain_states(axial: list[float], nu: float = 0.3, barrel: float = 0.3,
                        centre_z: float = 80.0) -> list[CylinderSpecimen]:
    """The specimen compressed to each axial strain about a fixed height, and barrelled.

    Parameters
    ----------
    axial : list of float
        Axial strains (compression negative).
    nu : float
        Radial strain ``-nu * axial``.
    barrel : float
        Extra radial strain ``barrel * |axial|`` at mid-height (parabolic, none at the ends).
    centre_z : float
        The height that stays put, mm (platens closing from both ends, so a view of the
        middle keeps its material in view).

    Returns
    -------
    list of CylinderSpecimen
    """
    specimen = CylinderSpecimen()
    return [specimen.deformed(axial=ea, radial=-nu * ea, barrel=barrel * abs(ea),
                              shift=(0.0, 0.0, -ea * (centre_z - specimen.z0))) for ea in axial]
