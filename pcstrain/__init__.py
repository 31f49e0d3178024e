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
# Propagation ends a parallel wave a few hundred times a match: OpenMP threads that spin
# between waves burn the cores a loaded machine's other processes (and the last thread
# of the wave) need, so idle threads sleep (measured at 1024^2, step 4, load 5-7:
# match 4.1-4.5 s wall, 4.1 s CPU sleeping; 5.6-7.7 s wall, 5.6 s CPU spinning).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from pcstrain._lazy import attach

__version__ = "0.1.0"

# Every name is imported from its module on first use, so ``import pcstrain`` (and the
# command line's start-up) loads none of scipy, OpenCV, numba, VTK or dask.
__getattr__, __dir__, __all__ = attach(__name__, {
    # cameras and calibration
    "Camera": "camera.model", "Cell": "camera.rig", "Rig": "camera.rig",
    "calibrate_camera": "camera.boards", "calibrate_stereo": "camera.boards", "detect": "camera.boards",
    "parse_board": "camera.boards", "calibrate_from_targets": "camera.dlt",
    "calibrate_sheet_image": "camera.sheet", "load_sheet": "camera.sheet",
    "load_rig": "io.calibration", "save_rig": "io.calibration", "import_calibration": "io.imports",
    "InputError": "errors", "read_grey": "io.images",
    # 2-D DIC
    "DICSettings": "dic.engine", "Reference": "dic.engine", "correlate": "dic.engine",
    "find_targets": "dic.ptv", "track_targets": "dic.ptv", "track_series": "dic.tracking",
    # 3-D points
    "triangulate": "stereo.triangulate", "StereoReconstructor": "stereo.reconstruct",
    "reconstruct_series": "pipeline.run",
    "PointSeries": "points", "read_series": "io.points_files", "write_points_csv": "io.points_files",
    # strain
    "surface_strain": "analysis.strain", "secant_modulus": "analysis.cylinder", "zone_strains": "analysis.cylinder",
    "zone_axial": "analysis.triaxial", "zone_radial": "analysis.triaxial", "table1": "analysis.triaxial",
    "find_section_peaks": "analysis.contact_patch", "force_correlation": "analysis.contact_patch",
    "section": "analysis.contact_patch",
    "smooth_series": "analysis.smoothing", "static_precision": "analysis.precision",
    # CAD and reports
    "compare": "cad.compare", "load_mesh": "cad.meshes",
    "animate": "render.animation", "strain_map": "render.maps", "write_strain_vtk": "io.vtk",
    "write_report": "pipeline.report",
})
