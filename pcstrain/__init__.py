"""pcstrain: stereo digital image correlation to 3-D point clouds to surface strain.

The public API, layer by layer (data flows one way: images -> correspondences ->
3-D points -> mesh -> strain -> reports):

- cameras and calibration: :class:`Camera`, :class:`Rig`, :class:`Cell`,
  :func:`load_rig` / :func:`save_rig` (calibration.json), board calibration
  (:func:`parse_board`, :func:`calibrate_camera`, :func:`calibrate_stereo`),
  calibration from known targets (:func:`calibrate_from_targets`), the cell-wall
  sheet (:func:`load_sheet`, :func:`calibrate_sheet_image`) and imports from other
  tools (:func:`import_calibration`);
- 2-D DIC: :class:`DICSettings`, :func:`correlate`, :class:`Reference` (prepare once,
  match many), :func:`track_series`, target dots (:func:`find_targets`, :func:`track_targets`);
- 3-D points: :func:`triangulate`, :class:`StereoReconstructor`, :func:`reconstruct_series`,
  :class:`PointSeries` (:func:`read_series`, :func:`write_points_csv`);
- strain: :func:`surface_strain`, cylinder zones (:func:`zone_strains`, :func:`secant_modulus`),
  contact-patch sections (:func:`section`, :func:`find_section_peaks`, :func:`force_correlation`);
- CAD: :func:`load_mesh`, :func:`compare`;
- reports: the figures of :mod:`pcstrain.render.plots`, :func:`strain_map`, :func:`write_strain_vtk`,
  :func:`animate`, :func:`write_report`.

Synthetic ground truth (rigs, scenes, renderers) lives in :mod:`pcstrain.synth`.
"""
import os

# open3d ships an older TBB than numba accepts; asking for OpenMP first avoids numba's
# warning (and its fallback) whenever both are loaded in one process.
os.environ.setdefault("NUMBA_THREADING_LAYER_PRIORITY", "omp workqueue tbb")

# Public names are imported on first use (PEP 562), so `pcstrain --help`, usage errors and the
# light commands start without loading OpenCV, SciPy, open3d and VTK.
_MODULES = {
    "pcstrain.camera.boards": ("calibrate_camera", "calibrate_stereo", "detect", "parse_board"),
    "pcstrain.camera.dlt": ("calibrate_from_targets",),
    "pcstrain.camera.model": ("Camera",),
    "pcstrain.camera.rig": ("Cell", "Rig"),
    "pcstrain.camera.sheet": ("calibrate_sheet_image", "load_sheet"),
    "pcstrain.errors": ("InputError",),
    "pcstrain.io.calibration": ("load_rig", "save_rig"),
    "pcstrain.io.images": ("read_grey",),
    "pcstrain.io.imports": ("import_calibration",),
    "pcstrain.stereo.triangulate": ("triangulate",),
    "pcstrain.analysis.contact_patch": ("find_section_peaks", "force_correlation", "section"),
    "pcstrain.analysis.cylinder": ("secant_modulus", "zone_strains"),
    "pcstrain.analysis.strain": ("surface_strain",),
    "pcstrain.cad.compare": ("compare",),
    "pcstrain.cad.meshes": ("load_mesh",),
    "pcstrain.dic.engine": ("DICSettings", "Reference", "correlate"),
    "pcstrain.dic.ptv": ("find_targets", "track_targets"),
    "pcstrain.dic.series": ("track_series",),
    "pcstrain.render.animation": ("animate",),
    "pcstrain.render.maps": ("strain_map", "write_strain_vtk"),
    "pcstrain.report": ("write_report",),
    "pcstrain.series": ("PointSeries", "read_series", "write_points_csv"),
    "pcstrain.stereo.reconstruct": ("StereoReconstructor",),
    "pcstrain.stereo.series": ("reconstruct_series",),
}
_EXPORTS = {name: module for module, names in _MODULES.items() for name in names}

__version__ = "0.1.0"

__all__ = [
    "Camera", "Cell", "DICSettings", "InputError", "PointSeries", "Reference", "Rig", "StereoReconstructor", "animate",
    "calibrate_camera", "calibrate_from_targets", "calibrate_sheet_image", "calibrate_stereo", "compare", "correlate",
    "detect", "find_section_peaks", "find_targets", "force_correlation", "import_calibration", "load_mesh", "load_rig",
    "load_sheet", "parse_board", "read_grey", "read_series", "reconstruct_series", "save_rig", "secant_modulus",
    "section", "strain_map", "surface_strain", "track_series", "track_targets", "triangulate", "write_points_csv",
    "write_report", "write_strain_vtk", "zone_strains",
]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'pcstrain' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
