"""Surface strain of a point-cloud series: CST strain per point and frame, relative to frame 0.

``plane``: local axes x = world X projected onto each triangle (y = n x x, n the
reference best-fit plane's normal towards the world origin, or ``normal``).
``cylinder``: x = circumferential (counter-clockwise about the axis), y = axial, and a
radial strain ``e_radial`` by one of two estimators (``radial``):

- ``hoop`` (default): the circumferential (hoop) stretch of the point's triangles. On a
  surface of revolution the material ring through a point keeps its circle, so its
  stretch is r / r0: the change of radius at that point, in the same measure. It needs
  no axis, so a rigid shift or tilt of the specimen gives none, and it has no bias from
  fitting a radius to the ~70 degree arc one camera pair sees.
- ``axis``: the change of each point's distance to an axis, fitted in each frame
  (``axis="frame"``; a rigid shift gives none, but on a partial arc the fitted radius
  trades off against the axis position, which biases it) or frame 0's axis
  (``axis="reference"``; unbiased but a rigid shift towards the cameras reads as radial
  strain). With both sides of the specimen seen (a 360 degree cloud), ``axis="frame"``
  is the change of diameter and separates a rigid shift from expansion.
"""
from __future__ import annotations

import logging

from dataclasses import dataclass, field

import numpy as np

from pcstrain.choices import Axis, Radial, Surface, Weighting
from pcstrain.errors import InputError
from pcstrain.mesh.cst import MEASURES, TriangleFrames, components, strain_tensor, triangle_frames
from pcstrain.mesh.noise import strain_sigma
from pcstrain.mesh.rigid import RigidMotion, fit_rigid
from pcstrain.mesh.surfaces import (CylinderFit, check_cylinder, check_plane, fit_cylinder, fit_plane, plane_coords,
                                    unroll)
from pcstrain.mesh.meshing import Mesh, delaunay_mesh, star_mesh
from pcstrain.points import PointSeries

log = logging.getLogger(__name__)

#: Linear (small) strain above this magnitude is warned about: its error grows with the strain.
SMALL_STRAIN_LIMIT = 0.05
#: Fewest valid points in a frame before its strain is refused rather than computed.
MIN_POINTS = 3
#: Every component :func:`surface_strain` computes, per surface, in the order of ``StrainField.values``.
COMPONENTS = {"plane": ("e_xx", "e_yy", "e_xy", "e_1", "e_2"),
              "cylinder": ("e_circ", "e_axial", "e_shear", "e_1", "e_2", "e_radial")}
#: The components a strain table (strain.csv) carries, per surface.
COLUMNS = {"plane": ("e_xx", "e_yy", "e_xy"), "cylinder": ("e_axial", "e_circ", "e_radial")}


@dataclass
class StrainField:
    """Per-point strain over a series: arrays (F, N), NaN where a point has no strain.

    ``names`` are the component names in the order of ``values`` (F, N, K) (see
    :data:`COMPONENTS`); ``valid`` (F, N) marks the points with a position, which
    ``positions`` (F, N, 3, mm) holds (NaN elsewhere). ``domain`` (N, 2, mm) is each
    point's reference position in the surface's flat domain, where the mesh was built:
    plane coordinates, or arc length and height on the unrolled cylinder.
    """

    surface: str
    measure: str
    names: tuple[str, ...]
    values: np.ndarray
    positions: np.ndarray
    valid: np.ndarray
    ids: np.ndarray
    mesh: Mesh
    frames0: TriangleFrames
    weights: np.ndarray | None
    domain: np.ndarray
    rigid: list[RigidMotion] = field(default_factory=list)
    cylinders: list[CylinderFit | None] = field(default_factory=list)
    radial: str = Radial.hoop.value

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[..., self.names.index(name)]

    @property
    def columns(self) -> tuple[str, ...]:
        """The components a strain table carries for this surface (:data:`COLUMNS`)."""
        return COLUMNS[self.surface]


def _radial_stretch(r: np.ndarray, r0: np.ndarray, measure: str) -> np.ndarray:
    lam = r / r0
    return {"stretch": lam - 1, "small": lam - 1, "green": 0.5 * (lam ** 2 - 1), "log": np.log(lam)}[measure]


def surface_strain(series: PointSeries, surface: str = "plane", measure: str = "stretch", spacing: int | None = None,
                   normal: np.ndarray | None = None, axis: str = "frame", weighting: str = "plain",
                   remove_rigid: bool = False, rigid_mask: np.ndarray | None = None,
                   radial: str = "hoop") -> StrainField:
    """CST strains of every frame relative to frame 0.

    Parameters
    ----------
    surface : "plane" or "cylinder"
    measure : "stretch" (U - I), "green", "log" or "small"
    spacing : int, optional
        Build the four triangles around each point from neighbours this many
        spacings away (the tyre paper's Fig. 38) instead of the Delaunay mesh.
    normal : (3,), optional
        Orientation of the plane normal (default: towards the world origin).
    axis : "frame" or "reference"
        With ``radial="axis"``: radial strain about the axis fitted in each frame, or frame 0's axis.
    weighting : "plain" or "area"
        How triangle strains are averaged at a point.
    remove_rigid : bool
        Fit and remove each frame's rigid motion (on ``rigid_mask`` points if given)
        before computing strain; needed only for ``small``, which is not rotation-free.
    radial : "hoop" or "axis"
        The cylinder's radial-strain estimator (see the module notes).

    Returns
    -------
    StrainField

    Raises
    ------
    InputError
        On an unknown option or a frame with too few valid points.
    """
    plan = StrainPlan.prepare(series, surface, measure, spacing, normal, axis, weighting, remove_rigid, rigid_mask,
                              radial)
    return plan.field(series, *plan.frames(series.positions, series.valid))


@dataclass
class StrainPlan:
    """Frame 0's part of a series' strain (mesh, reference triangles, surface fit), shared by every
    frame: :meth:`frames` computes any run of frames from it alone, in any order or process, and
    :meth:`field` assembles the runs. Make one with :meth:`prepare`."""

    surface: str
    measure: str
    axis: str
    radial: str
    remove_rigid: bool
    rigid_mask: np.ndarray | None
    ref: np.ndarray
    ref_valid: np.ndarray
    mesh: Mesh
    frames0: TriangleFrames
    weights: np.ndarray | None
    domain: np.ndarray  # (N, 2) reference positions in the flat domain the mesh was built in
    normal: np.ndarray | None  # plane: the reference normal
    cylinder: CylinderFit | None  # cylinder: frame 0's fit
    r0: np.ndarray | None  # cylinder: frame 0's radii

    @classmethod
    def prepare(cls, series: PointSeries, surface: str = "plane", measure: str = "stretch",
                spacing: int | None = None, normal: np.ndarray | None = None, axis: str = "frame",
                weighting: str = "plain", remove_rigid: bool = False, rigid_mask: np.ndarray | None = None,
                radial: str = "hoop") -> "StrainPlan":
        """Check the options and set up frame 0 (parameters as :func:`surface_strain`).

        Returns
        -------
        StrainPlan

        Raises
        ------
        InputError
            On an unknown option or a frame 0 with too few valid points.
        """
        if surface not in Surface.values():
            raise InputError(f"`surface` {surface!r}: choose plane or cylinder")
        if measure not in MEASURES:
            raise InputError(f"`measure` {measure!r}: choose one of {', '.join(MEASURES)}")
        if axis not in Axis.values():
            raise InputError(f"`axis` {axis!r}: choose frame or reference")
        if radial not in Radial.values():
            raise InputError(f"`radial` {radial!r}: choose hoop or axis")
        if radial == "hoop" and axis != "frame":
            raise InputError(f"`axis` {axis}: applies to `radial` axis (the hoop estimator uses no axis)")
        if weighting not in Weighting.values():
            raise InputError(f"weighting {weighting!r}: choose plain or area")
        ref = series.reference
        ref_valid = series.valid[0]
        if ref_valid.sum() < MIN_POINTS:
            raise InputError(f"frame 0: {int(ref_valid.sum())} valid points, too few for a mesh")
        n_ref = cyl0 = r0 = None
        if surface == "plane":
            plane = fit_plane(ref[ref_valid])
            check_plane(ref[ref_valid], plane)
            n_ref = plane.normal if normal is None else np.asarray(normal, float) / np.linalg.norm(normal)
            uv = plane_coords(ref, plane)
        else:
            cyl0 = fit_cylinder(ref[ref_valid])
            check_cylinder(ref[ref_valid], cyl0)  # frame 0's model; later frames may barrel
            uv = unroll(ref, cyl0)
            r0 = _radius(ref, cyl0)
        mesh = star_mesh(uv, spacing, ref_valid) if spacing is not None else delaunay_mesh(uv, ref_valid)
        plan = cls(surface, measure, axis, radial, remove_rigid, rigid_mask, ref, ref_valid, mesh, None, None, uv,
                   n_ref, cyl0, r0)
        tri = mesh.triangles
        plan.frames0 = triangle_frames(ref, tri, *plan._axes(ref[tri].mean(axis=1)))
        plan.weights = plan.frames0.area if weighting == "area" else None
        return plan

    def _axes(self, points: np.ndarray, cyl: CylinderFit | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Each triangle's local normal (or radial) direction and x direction at ``points``."""
        if self.surface == "plane":
            return self.normal, _world_x(self.normal)
        cyl = cyl or self.cylinder
        d = points - cyl.point
        out = d - np.outer(d @ cyl.axis, cyl.axis)
        out /= np.linalg.norm(out, axis=1, keepdims=True)
        return out, np.cross(cyl.axis, out)

    def frames(self, positions: np.ndarray, valid: np.ndarray, first: int = 0
               ) -> tuple[np.ndarray, list[RigidMotion], list[CylinderFit | None]]:
        """Strains of a run of frames.

        Parameters
        ----------
        positions : (k, N, 3) ndarray
            The frames' positions, mm.
        valid : (k, N) bool ndarray
        first : int
            The series index of the run's first frame (frame 0 is the reference).

        Returns
        -------
        values : (k, N, C) ndarray
            The components of :data:`COMPONENTS`, NaN where a point has no strain.
        rigid : list of RigidMotion
            Each frame's rigid motion from frame 0.
        cylinders : list of CylinderFit or None
            With ``cylinder``: the axis each frame's radial strain is about.

        Raises
        ------
        InputError
            On a frame with too few valid points (named by its series index).
        """
        names, tri, measure = COMPONENTS[self.surface], self.mesh.triangles, self.measure
        values = np.full((len(positions), positions.shape[1], len(names)), np.nan)
        rigid: list[RigidMotion] = []
        cylinders: list[CylinderFit | None] = []
        cyl0 = self.cylinder
        for i, (points, ok) in enumerate(zip(positions, valid)):
            f = first + i
            ok = ok & self.ref_valid
            pos = np.where(ok[:, None], points, np.nan)
            if ok.sum() < MIN_POINTS:
                raise InputError(f"frame {f}: {int(ok.sum())} valid points, too few for a mesh")
            motion = fit_rigid(self.ref, pos, self.rigid_mask)
            rigid.append(motion)
            if self.remove_rigid:
                pos = motion.remove(pos)
            # This frame's cylinder, fitted once, where the radial strain or the small-strain axes need it.
            current = cyl0
            if cyl0 is not None and f > 0 and (measure == "small" or (self.radial == "axis" and self.axis == "frame")):
                current = fit_cylinder(pos[ok], axis_guess=cyl0.axis)
            cur = None
            if measure == "small":
                cur = triangle_frames(pos, tri, *self._axes(pos[tri].mean(axis=1), current))
            eps, good = strain_tensor(self.frames0, pos, tri, measure, cur)
            values[i, :, :5] = self.mesh.average(components(eps), good, self.weights)
            if cyl0 is not None:
                about = cyl0 if self.axis == "reference" else current
                cylinders.append(about)
                if self.radial == "hoop":
                    values[i, :, 5] = values[i, :, 0]
                else:
                    values[i, :, 5] = np.where(ok, _radial_stretch(_radius(pos, about), self.r0, measure), np.nan)
                    values[i, ~np.isfinite(values[i, :, 0]), 5] = np.nan
        return values, rigid, cylinders

    def field(self, series: PointSeries, values: np.ndarray, rigid: list[RigidMotion],
              cylinders: list[CylinderFit | None]) -> StrainField:
        """The series' strain field from the :meth:`frames` of all its frames, in order.

        Parameters
        ----------
        series : PointSeries
        values, rigid, cylinders
            As :meth:`frames` returns them, joined over the series.

        Returns
        -------
        StrainField
        """
        if self.measure == "small":
            peak = float(np.nanmax(np.abs(values[..., :3]), initial=0.0))
            if peak > SMALL_STRAIN_LIMIT:
                log.warning("small (linear) strain reaches %.1f %%: beyond about %.0f %% it misstates rotation and "
                            "stretch; use `measure` stretch, green or log", 100 * peak, 100 * SMALL_STRAIN_LIMIT)
        valid = series.valid.copy()
        return StrainField(self.surface, self.measure, COMPONENTS[self.surface], values,
                           np.where(valid[..., None], series.positions, np.nan), valid, series.ids.copy(), self.mesh,
                           self.frames0, self.weights, self.domain, rigid, cylinders, self.radial)


def strain_sigma_series(field: StrainField, covariance: np.ndarray) -> np.ndarray:
    """Standard deviations (F, N, 3) of a field's first three components (e_xx, e_yy, e_xy for
    ``plane``; e_circ, e_axial, e_shear for ``cylinder``), propagated through the CST from
    each point's displacement covariance.

    Parameters
    ----------
    field : StrainField
    covariance : (F, N, 3, 3)
        Covariance of each point's displacement from frame 0 in each frame, mm^2 (e.g. the
        series file's ``displacement_covariance``).

    Returns
    -------
    (F, N, 3) ndarray, NaN where the point has no strain.

    Raises
    ------
    InputError
        When ``covariance`` does not match the field's frames and points.
    """
    F, N = field.values.shape[:2]
    covariance = np.asarray(covariance, float)
    if covariance.shape != (F, N, 3, 3):
        raise InputError(f"covariance has shape {covariance.shape}, the strain field needs ({F}, {N}, 3, 3)")
    tri = field.mesh.triangles
    out = np.full((F, N, 3), np.nan)
    for f in range(F):
        ok = np.all(np.isfinite(field.positions[f][tri]), axis=(1, 2))
        sigma = strain_sigma(field.mesh, field.frames0, covariance[f], ok, field.weights)
        out[f] = np.where(np.isfinite(field.values[f, :, :3]), sigma, np.nan)
    return out


def column_sigmas(field: StrainField, covariance: np.ndarray) -> dict[str, np.ndarray]:
    """Standard deviations of a strain table's columns (:attr:`StrainField.columns`), by name.

    The CST components come from :func:`strain_sigma_series`. The hoop radial strain is
    the circumferential one, so it has its sigma; the ``axis`` estimator's is the point's
    own radial displacement sigma over its reference radius (the axis fit, from every
    point, adds little).

    Parameters
    ----------
    field : StrainField
    covariance : (F, N, 3, 3)
        Each point's displacement covariance from frame 0, mm^2.

    Returns
    -------
    dict of str to (F, N) ndarray
        NaN where the point has no strain.
    """
    cst = strain_sigma_series(field, covariance)
    sigma = {name: cst[..., k] for k, name in enumerate(field.names[:3])}
    if field.surface == "cylinder":
        if field.radial == Radial.hoop.value:
            sigma["e_radial"] = sigma["e_circ"]
        else:
            cyl = field.cylinders[0]
            d = field.positions[0] - cyl.point
            n = d - np.outer(d @ cyl.axis, cyl.axis)
            r0 = np.linalg.norm(n, axis=1)
            n /= r0[:, None]
            var = np.einsum("ni,fnij,nj->fn", n, np.asarray(covariance, float), n)
            sigma["e_radial"] = np.where(np.isfinite(field["e_radial"]), np.sqrt(var) / r0, np.nan)
    return {name: sigma[name] for name in field.columns}


def _radius(points: np.ndarray, cyl: CylinderFit) -> np.ndarray:
    d = points - cyl.point
    return np.linalg.norm(d - np.outer(d @ cyl.axis, cyl.axis), axis=1)


def _world_x(n: np.ndarray) -> np.ndarray:
    ex = np.array([1.0, 0, 0])
    return np.array([0, 1.0, 0]) if abs(n @ ex) > 0.99 else ex
