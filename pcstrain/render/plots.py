"""2-D figures with matplotlib's Agg backend (no display needed), written atomically as PNG."""
from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pcstrain.io.atomic import atomic_path  # noqa: E402


def _save(fig, path: str | os.PathLike) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def unrolled_map(a: np.ndarray, z: np.ndarray, values: np.ndarray, path: str | os.PathLike, label: str,
                 limits: tuple[float, float] | None = None, title: str = "") -> None:
    """A cylinder strain map unrolled to (arc length, height), like the triaxial paper's Fig. 7."""
    ok = np.isfinite(values) & np.isfinite(a) & np.isfinite(z)
    fig, ax = plt.subplots(figsize=(5.5, 6))
    lo, hi = limits if limits is not None else (np.nanpercentile(values[ok], 1), np.nanpercentile(values[ok], 99))
    sc = ax.scatter(a[ok], z[ok], c=values[ok], s=6, cmap="jet", vmin=lo, vmax=hi)
    ax.set_xlabel("arc length r*theta (mm)")
    ax.set_ylabel("height z (mm)")
    ax.set_aspect("equal")
    ax.set_title(title)
    fig.colorbar(sc, ax=ax, label=label)
    fig.tight_layout()
    _save(fig, path)


def modulus_plot(axial: dict[str, np.ndarray], modulus: dict[str, np.ndarray], path: str | os.PathLike) -> None:
    """Secant modulus against axial strain (log axis) for several gauge zones."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for name in axial:
        ea, E = np.abs(axial[name]), modulus[name]
        ok = np.isfinite(E) & (ea > 0)
        ax.semilogx(100 * ea[ok], E[ok] / 1000, "o-", label=name)
    ax.set_xlabel("axial strain (%)")
    ax.set_ylabel("secant modulus (MPa)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    _save(fig, path)
