"""ICP of a point cloud to a CAD mesh
====================================

A cloud sampled from a bumpy part with 0.05 mm noise, turned 3 degrees and moved 2 mm, is
registered to the part's mesh by ICP from no motion; the histogram shows the point-to-mesh distances after the fit,
whose spread is the noise put in.
"""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402

import pcstrain  # noqa: E402

n = 80
x, y = np.meshgrid(np.linspace(-50, 50, n), np.linspace(-40, 40, n))
z = 3 * np.sin(x / 8) * np.cos(y / 6) + 2 * np.exp(-((x - 10) ** 2 + (y + 5) ** 2) / 100)
i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
a = (j * n + i).ravel()
faces = np.vstack([np.column_stack([a, a + 1, a + n]), np.column_stack([a + 1, a + n + 1, a + n])])
part = trimesh.Trimesh(np.column_stack([x.ravel(), y.ravel(), z.ravel()]), faces)
part.export("part.stl")
mesh = pcstrain.load_mesh("part.stl")

rng = np.random.default_rng(0)
points = part.sample(5000, seed=0) + rng.normal(0, 0.05, (5000, 3))
angle = np.radians(3.0)
R = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
cloud = points @ R.T + [2.0, 0.0, 0.0]
result = pcstrain.compare(cloud, mesh, init=np.eye(4))  # init=None: global search first
report, distances = result.report, result.distances
print(f"RMSE {report['rmse_mm']:.4f} mm, p99 {report['p99_mm']:.4f} mm over {report['n_points']} points")

fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
ax.hist(distances, bins=60, color="C0")
ax.axvline(report["p99_mm"], color="C3", ls="--", label=f"p99 {report['p99_mm']:.3f} mm")
ax.axvline(-report["p99_mm"], color="C3", ls="--")
ax.set(xlabel="signed distance to the mesh after ICP (mm)", ylabel="points", title="cloud against CAD")
ax.legend()
fig.savefig("icp.png", dpi=80)
