"""2-D DIC of an image pair
===========================

A rendered speckle and the same speckle stretched 2 % along x and moved 0.4 px down are
correlated; the displacement u and the strain e_xx of every subset are plotted, to be read
against the known warp (u = 0.02 (x - 128), e_xx = 0.02).
"""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import pcstrain  # noqa: E402
from pcstrain.synth import Speckle, render_speckle  # noqa: E402  (synthetic ground truth)

N, STRETCH, DOWN = 256, 0.02, 0.4
speckle = Speckle.random(N, N, seed=0)
ref = render_speckle(speckle, N, N, rng=np.random.default_rng(0))
cur = render_speckle(speckle, N, N, lambda x, y: ((x - N / 2) / (1 + STRETCH) + N / 2, y - DOWN),
                     rng=np.random.default_rng(1))
res = pcstrain.correlate(ref, cur, pcstrain.DICSettings(subset=31, step=8))
print(f"{res.valid.sum()} of {len(res.valid)} points; mean e_xx {np.nanmean(res.exx):.5f} (true {STRETCH}), "
      f"mean v {np.nanmean(res.v):.4f} px (true {DOWN})")

x, y = res.centres.T
fig, axes = plt.subplots(1, 3, figsize=(13, 4.2), constrained_layout=True)
axes[0].imshow(ref, cmap="gray")
axes[0].set_title("reference image")
for ax, values, label in ((axes[1], res.u, "u (px)"), (axes[2], res.exx, "e_xx")):
    dots = ax.scatter(x, y, c=values, s=14, cmap="viridis")
    ax.set(xlim=(0, N), ylim=(N, 0), aspect="equal", title=label)
    fig.colorbar(dots, ax=ax, shrink=0.8)
fig.savefig("dic_pair.png", dpi=80)
