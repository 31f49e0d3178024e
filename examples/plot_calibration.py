"""Stereo calibration from board images
=======================================

Eight views of a 7 x 6 dot grid are rendered into both cameras of a known stereo pair (small
320 x 240 cameras, so the example runs in seconds; noise 0.5 grey); :func:`pcstrain.calibrate_stereo`
recovers the rig. The bars are each view's RMS
reprojection error; the title compares the calibrated baseline with the true one.
"""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import pcstrain  # noqa: E402
from pcstrain.synth import board_views, look_at  # noqa: E402  (synthetic ground truth)

K = [[520.0, 0.0, 160.0], [0.0, 520.0, 120.0], [0.0, 0.0, 1.0]]
cameras = {}
for name, x in (("left", -60.0), ("right", 60.0)):
    R, t = look_at((x, 0.0, 0.0), (0.0, 0.0, 430.0), up=(0.0, -1.0, 0.0))
    cameras[name] = pcstrain.Camera(K=K, dist=[-0.05, 0.02, 0, 0, 0], R=R, t=t, image_size=(320, 240))
truth = pcstrain.Rig(cameras)
board = pcstrain.parse_board("circles:7:6:15")
left, right = board_views(truth, board, 8, seed=1, supersample=2)
rig, report = pcstrain.calibrate_stereo(board, [im.astype(np.uint8) for im in left],
                                        [im.astype(np.uint8) for im in right])
print("\n".join(report.lines()))
print(f"baseline {rig.baseline():.3f} mm (true {truth.baseline():.3f} mm)")

fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), constrained_layout=True)
axes[0].imshow(left[0], cmap="gray")
found = pcstrain.detect(board, left[0].astype(np.uint8))
if found is not None:
    axes[0].plot(*found.image_points.T, "r+", ms=8)
axes[0].set_title("left view 0 and the dots found")
axes[1].bar(report.view_names, report.view_rms_px)
axes[1].set(xlabel="views used", ylabel="RMS reprojection error (px)",
            title=f"baseline {rig.baseline():.2f} mm (true {truth.baseline():.2f} mm)")
fig.savefig("calibration.png", dpi=80)
