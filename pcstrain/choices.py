"""The fixed sets of words options take, one :class:`enum.Enum` per set (the single source of truth).

The library modules that define each choice derive their tuples from these, and keep
accepting the plain strings; the command line uses the Enums so that its help lists
the choices and a wrong word is a usage error. Only the standard library is imported
here, so ``pcstrain --help`` stays fast.
"""
from __future__ import annotations

from enum import Enum


class Choice(str, Enum):
    """A choice whose value is the word typed; ``str()`` gives that word."""

    def __str__(self) -> str:
        return self.value

    @classmethod
    def values(cls) -> tuple[str, ...]:
        """The accepted words, in order."""
        return tuple(m.value for m in cls)


class Lens(Choice):
    """Lens (distortion) models."""

    standard = "standard"
    rational = "rational"
    fisheye = "fisheye"


class Mode(Choice):
    """Matching modes: subset DIC, target dots by blob centroid, target dots by blob-guided DIC."""

    dic = "dic"
    ptv = "ptv"
    hybrid = "hybrid"


class Reference(Choice):
    """What each frame is matched against: frame 0, or the previous frame (tracked)."""

    first = "first"
    previous = "previous"


class Surface(Choice):
    """Surfaces strain is computed on."""

    plane = "plane"
    cylinder = "cylinder"


class Measure(Choice):
    """Strain measures of the constant strain triangle (see :mod:`pcstrain.mesh.cst`)."""

    stretch = "stretch"
    green = "green"
    log = "log"
    small = "small"


class Axis(Choice):
    """The cylinder axis radial strain is measured about: each frame's fitted axis, or frame 0's."""

    frame = "frame"
    reference = "reference"


class Radial(Choice):
    """Cylinder e_radial estimators: the hoop stretch, or the change of distance to an axis."""

    hoop = "hoop"
    axis = "axis"


class Weighting(Choice):
    """How the triangles at a point are averaged: plainly or by area."""

    plain = "plain"
    area = "area"
