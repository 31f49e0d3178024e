"""2-D figures with matplotlib's Agg backend (no display needed), written atomically as PNG."""
from __future__ import annotations

import os
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pcstrain._atomic import atomic_path  # noqa: E402

if TYPE_CHECKING:
    from pcstrain.analysis.contact_patch import Peak, Section


def _save(fig, path: str | os.PathLike) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def field_map(x: np.ndarray, y: np.ndarray, values: np.ndarray, path: str | os.PathLike, label: str,
              limits: tuple[float, float] | None = None, title: str = "", xlabel: str = "x (mm)",
              ylabel: str = "y (mm)") -> None:
    """A strain field on flat surface coordinates, one dot per point (lost points left out).

    Pass the same ``limits`` for every frame of a series so colours compare.
    """
    ok = np.isfinite(values) & np.isfinite(x) & np.isfinite(y)
    span = (np.nanmax(y[ok]) - np.nanmin(y[ok])) / max(np.nanmax(x[ok]) - np.nanmin(x[ok]), 1e-9) if ok.any() else 1.0
    fig, ax = plt.subplots(figsize=(7.0, float(np.clip(1.5 + 5.0 * span, 3.0, 7.5))) if span < 1 else (5.5, 6))
    lo, hi = limits if limits is not None else (np.nanpercentile(values[ok], 1), np.nanpercentile(values[ok], 99))
    sc = ax.scatter(x[ok], y[ok], c=values[ok], s=6, cmap="jet", vmin=lo, vmax=hi)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_aspect("equal")
    ax.set_title(title)
    fig.colorbar(sc, ax=ax, label=label)
    fig.tight_layout()
    _save(fig, path)


def unrolled_map(a: np.ndarray, z: np.ndarray, values: np.ndarray, path: str | os.PathLike, label: str,
                 limits: tuple[float, float] | None = None, title: str = "") -> None:
    """A cylinder strain map unrolled to (arc length, height), like the triaxial paper's Fig. 7.

    Parameters
    ----------
    a, z : (N,) ndarray
        Arc length and height, mm (:func:`pcstrain.mesh.unroll`).
    values : (N,) ndarray
    path : path-like
        The PNG.
    label : str
    limits : (float, float), optional
    title : str
    """
    field_map(a, z, values, path, label, limits, title, "arc length r*theta (mm)", "height z (mm)")


def modulus_plot(axial: dict[str, np.ndarray], modulus: dict[str, np.ndarray], path: str | os.PathLike,
                 scatter: dict[str, np.ndarray] | None = None) -> None:
    """Secant modulus against axial strain (log axis) for several gauge zones.

    Parameters
    ----------
    axial, modulus : dict of str to (F,) ndarray
        Per zone.
    path : path-like
        The PNG.
    scatter : dict of str to (F,) ndarray, optional
        Relative standard deviation per frame: a band of +-1 standard deviation round each curve.
    """
    fig, ax = plt.subplots(figsize=(6, 4))
    for name in axial:
        ea, E = np.abs(axial[name]), modulus[name]
        ok = np.isfinite(E) & (ea > 0)
        line, = ax.semilogx(100 * ea[ok], E[ok] / 1000, "o-", label=name)
        if scatter is not None and name in scatter:
            rel = np.where(np.isfinite(scatter[name]), scatter[name], 0.0)[ok]
            order = np.argsort(ea[ok])
            lo, hi = (E[ok] * (1 - rel)) / 1000, (E[ok] * (1 + rel)) / 1000
            ax.fill_between(100 * ea[ok][order], lo[order], hi[order], color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("axial strain (%)")
    ax.set_ylabel("secant modulus (MPa)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    _save(fig, path)


def section_plot(sections: dict[str, "Section"], path: str | os.PathLike, label: str,
                 peaks: dict[str, list["Peak"]] | None = None, title: str = "") -> None:
    """Strain sections: raw points, the smoothed line and the peaks found on it."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for (name, sec), colour in zip(sections.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"]):
        ax.plot(sec.s, sec.raw, ".", ms=3, alpha=0.35, color=colour)
        ax.plot(sec.s, sec.smooth, "-", color=colour, label=f"{name} (smoothed)")
        for p in (peaks or {}).get(name, []):
            ax.plot(p.s, p.value, "v" if p.kind == "min" else "^", ms=9, color=colour, mec="black")
    ax.set_xlabel("position along the section (mm)")
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    _save(fig, path)


def load_plot(strain: np.ndarray, load: np.ndarray, slope: float, intercept: float, r2: float,
              path: str | os.PathLike, xlabel: str, ylabel: str) -> None:
    """Load against strain with its linear fit.

    Parameters
    ----------
    strain, load : (n,) ndarray
    slope, intercept, r2 : float
        The fit (e.g. :func:`pcstrain.analysis.force_correlation`).
    path : path-like
        The PNG.
    xlabel, ylabel : str
    """
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(strain, load, "o", label="measured")
    xs = np.linspace(np.nanmin(strain), np.nanmax(strain), 50)
    ax.plot(xs, slope * xs + intercept, "-", label=f"fit: {slope:.4g} x + {intercept:.4g} (R² {r2:.4f})")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def histogram_plot(histograms: dict[str, tuple[np.ndarray, np.ndarray]], path: str | os.PathLike,
                   marks: dict[str, float] | None = None, xlabel: str = "signed distance to CAD (mm)") -> None:
    """Error histograms as densities, with vertical marks (e.g. p99).

    Parameters
    ----------
    histograms : dict of str to (edges, counts)
    path : path-like
        The PNG.
    marks : dict of str to float, optional
        Label -> x position.
    xlabel : str
    """
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, (edges, counts) in histograms.items():
        edges, counts = np.asarray(edges, float), np.asarray(counts, float)
        ax.stairs(counts / max(counts.sum(), 1) / np.diff(edges), edges, label=name)
    for name, x in (marks or {}).items():
        ax.axvline(x, ls="--", lw=1, color="grey")
        ax.text(x, ax.get_ylim()[1] * 0.9, f" {name}", fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("density (1/mm)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def quality_map(x: np.ndarray, y: np.ndarray, zncc: np.ndarray, valid: np.ndarray, path: str | os.PathLike,
                image_size: tuple[int, int] | None = None, title: str = "", valid0: np.ndarray | None = None,
                subset: np.ndarray | None = None) -> None:
    """DIC quality in the reference image: ZNCC of every valid point, lost points as black crosses
    (with ``valid0``, points never matched in frame 0, e.g. not seen by every camera, in grey; with
    ``subset``, the adaptive subset size per point, points that needed more than the smallest size
    ringed, the ring growing with the size)."""
    fig, ax = plt.subplots(figsize=(6.5, 5))
    v = np.asarray(valid, bool)
    if valid0 is not None:
        never = ~np.asarray(valid0, bool)
        ax.plot(x[never], y[never], ".", color="lightgrey", ms=3, label=f"not matched in frame 0 ({int(never.sum())})")
        x, y, zncc, v = x[~never], y[~never], zncc[~never], v[~never]
    sc = ax.scatter(x[v], y[v], c=zncc[v], s=5, cmap="viridis", vmin=max(0.9, float(np.nanmin(zncc[v])) if v.any() else 0.9),
                    vmax=1.0)
    ax.plot(x[~v], y[~v], "x", color="black", ms=4, label=f"lost ({int((~v).sum())})")
    if subset is not None:
        size = np.asarray(subset, float)[~never] if valid0 is not None else np.asarray(subset, float)
        base = np.nanmin(size[v]) if v.any() else np.nan
        grown = v & (size > base)
        if grown.any():
            ax.scatter(x[grown], y[grown], s=4 + 2.0 * (size[grown] - base), facecolors="none", edgecolors="tab:red",
                       linewidths=0.6, label=f"grown subset ({int(grown.sum())}, {base:.0f} to "
                                             f"{np.nanmax(size[grown]):.0f} px)")
    if image_size is not None:
        ax.set_xlim(0, image_size[0])
        ax.set_ylim(image_size[1], 0)
    else:
        ax.invert_yaxis()
    ax.set_aspect("equal")
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="lower right")
    fig.colorbar(sc, ax=ax, label="ZNCC")
    fig.tight_layout()
    _save(fig, path)


def reprojection_plot(names: list[str], rms_px: np.ndarray, path: str | os.PathLike, title: str = "") -> None:
    """Calibration reprojection error per view (or per camera), with the overall RMS."""
    rms_px = np.asarray(rms_px, float)
    fig, ax = plt.subplots(figsize=(max(4.0, 0.35 * len(names) + 2), 3.5))
    ax.bar(range(len(names)), rms_px, color="tab:blue")
    total = float(np.sqrt(np.mean(rms_px ** 2))) if len(rms_px) else float("nan")
    ax.axhline(total, ls="--", color="black", lw=1, label=f"RMS {total:.3f} px")
    ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("reprojection RMS (px)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def series_plot(frames: np.ndarray, curves: dict[str, np.ndarray], path: str | os.PathLike, ylabel: str,
                title: str = "") -> None:
    """Values over the frames, one line per named curve (gauges, inspected points)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, values in curves.items():
        ax.plot(frames, values, "o-", ms=3, label=name)
    ax.set_xlabel("frame")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def epipolar_plot(epipolar: dict[str, dict[str, np.ndarray]], path: str | os.PathLike) -> None:
    """Stereo epipolar error distribution: per camera pair, a box per view of its points' distances (px)."""
    pairs = list(epipolar)
    n_views = max((len(v) for v in epipolar.values()), default=1)
    fig, axes = plt.subplots(len(pairs), 1, figsize=(max(6.0, 0.35 * n_views + 2), 2.8 * len(pairs)), squeeze=False)
    for ax, pair in zip(axes[:, 0], pairs):
        views = epipolar[pair]
        ax.boxplot(list(views.values()), whis=(0, 95), showfliers=False)
        ax.set_xticks(range(1, len(views) + 1), list(views), rotation=60, ha="right", fontsize=7)
        ax.set_ylabel("epipolar distance (px)")
        d = np.concatenate(list(views.values()))
        ax.set_title(f"{pair}: RMS {np.sqrt(np.mean(d ** 2)):.3f} px (boxes: quartiles, whiskers to 95 %)", fontsize=8)
    fig.tight_layout()
    _save(fig, path)
