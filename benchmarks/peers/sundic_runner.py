"""Runs inside the peers' own environment (never the project's): SUN-DIC on one image pair.

    python sundic_runner.py FOLDER SUBSET STEP  ->  prints one JSON line
"""
import json
import sys
import tempfile
import time

import numpy as np
from sundic import post_process, settings as sdset, sundic


def main(folder: str, subset: int, step: int) -> None:
    s = sdset.Settings()
    s.ImageFolder = folder
    s.SubsetSize = subset
    s.StepSize = step
    s.ShapeFunctions = "Affine"
    s.ReferenceStrategy = "Absolute"
    s.GaussianBlurSize = 0
    s.CPUCount = 2
    s.DebugLevel = 0
    s.ROI = [0, 0, 0, 0]
    with tempfile.TemporaryDirectory() as tmp:
        out = f"{tmp}/results.sdic"
        t0 = time.perf_counter()
        sundic.planarDICLocal(s, out)
        dt = time.perf_counter() - t0
        disp, _, _ = post_process.getDisplacements(out, -1)
    u, v = disp[:, 3], disp[:, 4]
    ok = np.isfinite(u) & np.isfinite(v)
    print(json.dumps({"points": int(ok.sum()), "seconds": dt, "mean_u": float(np.mean(u[ok])),
                      "mean_v": float(np.mean(v[ok])), "std_u": float(np.std(u[ok])), "std_v": float(np.std(v[ok]))}))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
