"""CAD meshes: loading, checks, and exact closest points (open3d ray-casting scene)."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pcstrain.cad.o3d import open3d
from pcstrain.errors import InputError


@dataclass
class CadMesh:
    """A triangle mesh (float64 vertices, int faces) with a closest-point query prepared once.

    The query runs in float32 about the mesh's centroid, so precision does not
    depend on where the part sits in its coordinate system.
    """

    vertices: np.ndarray
    faces: np.ndarray
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        o3d = open3d()
        self.centre = self.vertices.mean(axis=0)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor((self.vertices - self.centre).astype(np.float32)),
                                 o3d.core.Tensor(self.faces.astype(np.uint32)))
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        self.face_normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    @property
    def extent(self) -> float:
        return float(np.linalg.norm(np.ptp(self.vertices, axis=0)))

    def closest(self, points: np.ndarray, chunk: int = 500_000) -> tuple[np.ndarray, np.ndarray]:
        """Closest points on the mesh (N, 3) and the face each lies on (N,)."""
        o3d = open3d()
        P = np.asarray(points, float) - self.centre
        out = np.empty_like(P)
        face = np.empty(len(P), np.int64)
        for a in range(0, len(P), chunk):
            q = o3d.core.Tensor(P[a:a + chunk].astype(np.float32))
            ans = self.scene.compute_closest_points(q)
            out[a:a + chunk] = ans["points"].numpy()
            face[a:a + chunk] = ans["primitive_ids"].numpy()
        return out + self.centre, face

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance to the mesh, positive on the side its face normals point to."""
        P = np.asarray(points, float)
        q, face = self.closest(P)
        n = self.face_normals[face]
        tri = self.vertices[self.faces[face]]
        d_plane = np.sum((P - tri[:, 0]) * n, axis=1)
        # Where the foot of the perpendicular lies inside the face, the plane distance is
        # exact in float64; elsewhere (edges, vertices) use the closest point itself.
        foot = P - d_plane[:, None] * n
        inside = np.ones(len(P), bool)
        for a, b in ((0, 1), (1, 2), (2, 0)):
            edge = tri[:, b] - tri[:, a]
            inside &= np.sum(np.cross(edge, foot - tri[:, a]) * n, axis=1) >= 0
        d = np.linalg.norm(P - q, axis=1)
        return np.where(inside, d_plane, np.where(d_plane >= 0, d, -d))


def load_mesh(path: str | os.PathLike) -> CadMesh:
    """Read a CAD mesh (STL, OBJ or PLY); empty or unreadable meshes are errors, defects are warnings.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    CadMesh
        Vertices in mm, triangles, and the warnings (holes, duplicate faces) to report.

    Raises
    ------
    InputError
        On a missing, empty or unreadable file.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such mesh file")
    try:
        # Unprocessed first: processing would silently drop the faces of non-finite vertices.
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise InputError(f"{path}: not a readable mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{path}: the mesh has no triangles")
    bad = ~np.all(np.isfinite(np.asarray(mesh.vertices, float)), axis=1)
    if bad.any():
        faces = int(np.any(bad[np.asarray(mesh.faces)], axis=1).sum())
        raise InputError(f"{path}: {int(bad.sum())} of {len(bad)} vertices have NaN or Inf coordinates "
                         f"({faces} of {len(mesh.faces)} faces use them); repair the mesh")
    mesh.process()
    warnings = []
    if not mesh.is_watertight:
        warnings.append(f"{path.name}: mesh is not watertight (open or non-manifold edges); signed distances "
                        "use the nearest face's normal")
    return CadMesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64), warnings)
