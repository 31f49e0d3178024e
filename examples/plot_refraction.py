"""A ray refracted through the triaxial cell
============================================

A fan of camera rays crosses the cell wall (acrylic, n = 1.49) into the water (n = 1.33) in the
a cross-section of the cell. Each ray bends twice; the dashed lines are where
the rays would go if the cell were ignored, which is what an uncorrected stereo rig assumes.
"""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import pcstrain  # noqa: E402
from pcstrain.optics import trace_into_cell  # noqa: E402

cell = pcstrain.Cell(r_inner=45.0, r_outer=50.0, n_wall=1.49, n_inside=1.33)
camera = np.array([0.0, -300.0, 0.0])
angles = np.radians(np.linspace(-8.0, 8.0, 9))
directions = np.column_stack([np.sin(angles), np.cos(angles), np.zeros_like(angles)])
fluid = trace_into_cell(cell, camera, directions)

# Where each ray meets the outer wall (for the drawing: camera ray and circle r_outer).
b = directions @ camera
s = -b - np.sqrt(b ** 2 - (camera @ camera - cell.r_outer ** 2))
entry = camera + s[:, None] * directions

fig, ax = plt.subplots(figsize=(7, 7), constrained_layout=True)
t = np.linspace(0, 2 * np.pi, 200)
for r, style in ((cell.r_outer, "k-"), (cell.r_inner, "k-")):
    ax.plot(r * np.cos(t), r * np.sin(t), style, lw=1)
for k in range(len(angles)):
    far = fluid.origins[k] + 90.0 * fluid.directions[k]
    ax.plot([camera[0], entry[k, 0]], [camera[1], entry[k, 1]], "C0", lw=1)
    ax.plot([entry[k, 0], fluid.origins[k, 0]], [entry[k, 1], fluid.origins[k, 1]], "C1", lw=2)
    ax.plot([fluid.origins[k, 0], far[0]], [fluid.origins[k, 1], far[1]], "C2", lw=1)
    straight = camera + (s[k] + 100.0) * directions[k]
    ax.plot([entry[k, 0], straight[0]], [entry[k, 1], straight[1]], "C3--", lw=0.8)
ax.set(xlim=(-70, 70), ylim=(-80, 60), aspect="equal", xlabel="x (mm)", ylabel="y (mm)",
       title="camera rays into the cell\nair (blue), wall (orange), water (green); cell ignored (red, dashed)")
print("rays entering the water:", int(np.sum(fluid.status == 0)), "of", len(angles))
fig.savefig("refraction.png", dpi=80)
