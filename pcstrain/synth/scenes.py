"""Ground-truth scenes for stereo reconstruction: speckled specimens seen through a cell or
by a wide-baseline pair, deformed by known fields, rendered by exact ray tracing.

Material coordinates of the cylinder specimen: a = R0 * theta (arc length at the
undeformed radius, counter-clockwise seen from +Z) and Z (height). Its deformation
is uniform axial strain, uniform radial strain and a rigid translation, so every
material point's current position is known exactly.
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
    """A speckled circular cylinder (axis Z through the origin), uniformly strained and shifted."""

    radius: float = 37.5
    height: float = 150.0
    z0: float = 5.0
    axial: float = 0.0
    radial: float = 0.0
    shift: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def deformed(self, axial: float = 0.0, radial: float = 0.0, shift=(0.0, 0.0, 0.0)) -> "CylinderSpecimen":
        return CylinderSpecimen(self.radius, self.height, self.z0, axial, radial, np.asarray(shift, float))

    def position(self, a: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """Current 3-D position of material points (a, Z)."""
        th = np.asarray(a, float) / self.radius
        r = self.radius * (1 + self.radial)
        return np.column_stack([r * np.cos(th), r * np.sin(th), self.z0 + (np.asarray(Z) - self.z0) * (1 + self.axial)]) + self.shift

    def intersect(self, origin: np.ndarray, d: np.ndarray):
        o = np.broadcast_to(origin, d.shape) - self.shift
        s = cylinder_hit(o, d, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), self.radius * (1 + self.radial))
        s = np.where(s > 0, s, np.nan)
        P = o + d * s[:, None]
        a = self.radius * np.arctan2(P[:, 1], P[:, 0])
        Z = self.z0 + (P[:, 2] - self.z0) / (1 + self.axial)
        s = np.where((Z >= self.z0) & (Z <= self.z0 + self.height), s, np.nan)
        return s, a, Z


@dataclass
class ThroughCell:
    """A surface seen through the cell wall: camera rays are refracted before they meet it."""

    surface: CylinderSpecimen
    cell: Cell | None

    def intersect(self, origin: np.ndarray, d: np.ndarray):
        if self.cell is None:
            return self.surface.intersect(origin, d)
        rays = trace_into_cell(self.cell, origin, d)
        return self.surface.intersect(rays.origins, rays.directions)


def render_specimen(camera: Camera, specimen: CylinderSpecimen, speckle: Speckle, cell: Cell | None, *,
                    supersample: int = 2, noise: float = 1.0, rng: np.random.Generator | None = None) -> np.ndarray:
    """One camera's image of the specimen through the cell (8-bit)."""
    return render(camera, ThroughCell(specimen, cell), speckle.evaluate, supersample=supersample, noise=noise,
                  dark=30.0, bright=220.0, background=15.0, rng=rng)


def specimen_speckle(specimen: CylinderSpecimen, size_mm: float = 0.25, seed: int = 0) -> Speckle:
    """Speckle over the specimen's unrolled surface (a, Z), blobs ``size_mm`` across."""
    circumference = 2 * np.pi * specimen.radius
    sp = Speckle.random(circumference, specimen.height + 2 * specimen.z0, radius=size_mm / 2, density=0.5, seed=seed)
    sp.centres[:, 0] -= circumference / 2  # a in [-pi R, pi R]
    return Speckle.from_centres(sp.centres, sp.radius)
