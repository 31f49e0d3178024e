"""Runs inside the peers' own environment (never the project's): AL-DIC's local IC-GN on one image pair
(one ADMM pass, i.e. the local step only). AL-DIC needs a power-of-two step and an even window.

    python aldic_runner.py FOLDER SUBSET STEP  ->  prints one JSON line
"""
import json
import sys
import time

import cv2
import numpy as np
from al_dic.core.config import dicpara_default
from al_dic.core.data_structures import GridxyROIRange
from al_dic.core.pipeline import run_aldic


def main(folder: str, subset: int, step: int) -> None:
    ref = cv2.imread(f"{folder}/img_0.png", cv2.IMREAD_GRAYSCALE).astype(float) / 255.0
    cur = cv2.imread(f"{folder}/img_1.png", cv2.IMREAD_GRAYSCALE).astype(float) / 255.0
    h, w = ref.shape
    m = subset
    para = dicpara_default(winsize=subset + 1, winstepsize=step,
                           gridxy_roi_range=GridxyROIRange(gridx=(m, w - 1 - m), gridy=(m, h - 1 - m)),
                           admm_max_iter=1, show_plots=False)
    mask = np.ones_like(ref)
    run_aldic(para, [ref, cur], [mask, mask], compute_strain=False)  # compiles the numba kernels
    t0 = time.perf_counter()
    res = run_aldic(para, [ref, cur], [mask, mask], compute_strain=False)
    dt = time.perf_counter() - t0
    U = np.asarray(res.result_disp[0].U).reshape(-1, 2)
    ok = np.all(np.isfinite(U), axis=1)
    print(json.dumps({"points": int(ok.sum()), "seconds": dt, "mean_u": float(U[ok, 0].mean()),
                      "mean_v": float(U[ok, 1].mean()), "std_u": float(U[ok, 0].std()), "std_v": float(U[ok, 1].std())}))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
