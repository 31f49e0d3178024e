"""CST strain of a known deformation
====================================

A 40 x 28 mm grid of points is stretched 1 % along x, compressed 0.3 % along y and sheared
(displacement gradient 0.004 both ways); :func:`pcstrain.surface_strain` computes the strain of
the constant-strain triangles between the points. The stretch tensor of this homogeneous
deformation is uniform, so every point shows the same e_xx.
"""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import pcstrain  # noqa: E402

x, y = np.meshgrid(np.arange(0.0, 41.0, 2.0), np.arange(0.0, 29.0, 2.0))
ref = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
F = np.array([[1.010, 0.004, 0.0], [0.004, 0.997, 0.0], [0.0, 0.0, 1.0]])
series = pcstrain.PointSeries.from_arrays(np.stack([ref, ref @ F.T]))
field = pcstrain.surface_strain(series, "plane")

# The exact stretch tensor U - I (F here is symmetric and positive, so U = F).
expected = F[0, 0] - 1.0
exx = field["e_xx"][1]
print(f"e_xx {np.nanmin(exx):.6f} to {np.nanmax(exx):.6f} (exact {expected:.6f})")

fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
dots = ax.scatter(ref[:, 0], ref[:, 1], c=exx, s=40, cmap="viridis", vmin=expected - 1e-4, vmax=expected + 1e-4)
ax.triplot(ref[:, 0], ref[:, 1], field.mesh.triangles, lw=0.3, color="0.6")
ax.set(aspect="equal", xlabel="x (mm)", ylabel="y (mm)", title="e_xx of a uniform 1 % stretch (exact 0.0100)")
fig.colorbar(dots, ax=ax, label="e_xx")
fig.savefig("cst_strain.png", dpi=80)
