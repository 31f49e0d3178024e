"""One self-contained HTML page indexing the figures, tables and settings of one results folder.

Figures (PNG, GIF) are embedded with captions, so the page can be mailed or archived alone;
notes (``*.md``) are rendered to HTML; tables are summarised (points per frame, mean strain
per frame, the head of any other CSV); JSON files (the run's settings, calibration, reports)
are shown as tables of their fields. Only one results folder is described: its own files and
the subfolders pcstrain writes figures into; everything else found there is named as skipped.
A folder left by an interrupted run is recognised and said to be incomplete, never presented
as a result.
"""
from __future__ import annotations

import base64
import fnmatch
import html
import json
from pathlib import Path

import pandas as pd
from markdown_it import MarkdownIt

from pcstrain.errors import InputError
from pcstrain.pipeline.frames import FrameStore
from pcstrain._atomic import atomic_open

#: Subfolders of a results folder whose figures belong to it (per-frame strain maps).
FIGURE_SUBFOLDERS = ("maps", "maps3d")
#: Subfolders pcstrain writes that hold no figures for the page, and what they are.
DATA_SUBFOLDERS = {"images": "input images", "frames": "per-frame files of reconstruct (resume)",
                   "*_frames": "VTK frames of a ParaView series"}
MAX_FIGURE_BYTES = 20 * 2 ** 20
MAX_EMBEDDED_BYTES = 100 * 2 ** 20
_SIGNATURES = {b"\x89PNG\r\n\x1a\n": "png", b"GIF87a": "gif", b"GIF89a": "gif"}

#: Captions of the figures pcstrain writes (file-name pattern -> description).
CAPTIONS = {
    "map3d_*.png": "3-D strain map on the deformed surface, last frame",
    "map3d_*.gif": "3-D strain map, every frame",
    "map_*.png": "strain map (unrolled surface)",
    "*.gif": "animation of the strain maps, one colour scale for every frame",
    "modulus.png": "secant modulus against axial strain",
    "secant_modulus.png": "secant modulus against axial strain",
    "dic_quality.png": "DIC quality: ZNCC of every point, points lost since the reference marked",
    "calibration_reprojection.png": "calibration: RMS reprojection error per camera or view",
    "*histogram*.png": "histogram of point-to-mesh distances",
    "section_*.png": "strain along a section through the contact patch",
    "load_vs_strain.png": "load against strain, with the fitted line",
}

_STYLE = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
          "h1{font-size:1.6em}h2{font-size:1.3em;border-bottom:1px solid #ddd;padding-bottom:2px;margin-top:1.6em}"
          "h3{font-size:1.1em}"
          "table{border-collapse:collapse;font-size:13px;margin:6px 0}td,th{border:1px solid #ccc;padding:2px 6px;"
          "text-align:right}th{background:#f0f0f0}table.fields td,table.fields th{text-align:left}table.fields td{font-family:monospace}"
          "img{max-width:100%;border:1px solid #ddd}figure{display:inline-block;margin:6px;max-width:48%;"
          "vertical-align:top}figcaption{font-size:13px}figcaption code{color:#666}"
          ".warn{color:#a00;font-weight:bold}.skipped{color:#555;font-size:13px}nav{font-size:13px}")


def _status(folder: Path) -> list[str]:
    """Warnings about a run that did not finish."""
    out = []
    store = FrameStore(folder)
    frames = store.saved()
    if frames and not (folder / "points.csv").exists():
        out.append(f"incomplete run: {len(frames)} frame files in {store.folder} but no points.csv "
                   f"(rerun pcstrain reconstruct with the same arguments to resume)")
    places = [folder] + [folder / d for d in (FrameStore.FOLDER, *FIGURE_SUBFOLDERS) if (folder / d).is_dir()]
    parts = sorted(p.name for d in places for p in d.glob(".*.part*"))
    if parts:
        out.append(f"{len(parts)} unfinished temporary files (an interrupted write): {', '.join(parts[:3])}")
    return out


def _caption(rel: str) -> str:
    name = Path(rel).name
    for pattern, text in CAPTIONS.items():
        if fnmatch.fnmatch(name, pattern):
            return text
    return Path(rel).stem.replace("_", " ")


def _figure_kind(path: Path) -> tuple[str | None, str]:
    """(mime subtype, "") for an embeddable figure, else (None, why it is skipped)."""
    if path.is_symlink() and not path.exists():
        return None, "a broken symbolic link"
    if path.is_dir():
        return None, "a folder, not an image"
    if not path.is_file():
        return None, "not a regular file"
    size = path.stat().st_size
    if size > MAX_FIGURE_BYTES:
        return None, f"{size / 2 ** 20:.0f} MB, larger than {MAX_FIGURE_BYTES // 2 ** 20} MB"
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError as exc:
        return None, f"unreadable ({exc.strerror})"
    kind = next((k for sig, k in _SIGNATURES.items() if head.startswith(sig)), None)
    return (kind, "") if kind else (None, "not a PNG or GIF image")


def _table(df: pd.DataFrame) -> str:
    return df.to_html(index=False, float_format=lambda v: f"{v:.6g}", na_rep="", border=0)


def _csv_summary(path: Path) -> str:
    df = pd.read_csv(path)
    if not {"frame", "id"} <= set(df.columns):
        return _table(df.head(20)) + (f"<p>first 20 of {len(df)} rows</p>" if len(df) > 20 else "")
    notes = []
    numeric = {}
    for c in [c for c in df.columns if c.startswith("e_") or c == "valid"]:
        numeric[c] = pd.to_numeric(df[c], errors="coerce")
        bad = int(numeric[c].isna().sum() - df[c].isna().sum())
        if bad:
            notes.append(f"column {c}: {bad} of {len(df)} values are not numbers; left out of the means")
    strain_cols = [c for c in numeric if c != "valid"]
    summary = df[["frame", "id"]].assign(**numeric)
    agg = {"id": "count", **({"valid": "sum"} if "valid" in numeric else {}), **{c: "mean" for c in strain_cols}}
    per = summary.groupby("frame").agg(agg).reset_index()
    per = per.rename(columns={"id": "points", "valid": "valid points", **{c: f"mean {c}" for c in strain_cols}})
    return _table(per) + "".join(f'<p class="warn">{html.escape(n)}</p>' for n in notes)


def _value(v) -> str:
    if isinstance(v, list) and len(v) > 16 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        return f"{len(v)} numbers, {min(v):.6g} to {max(v):.6g}"
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)


def _fields(obj, prefix: str = "") -> list[tuple[str, str]]:
    """A JSON document as (dotted key, value) rows; nested objects flattened, long number lists summarised."""
    if isinstance(obj, dict) and obj:
        return [row for k, v in obj.items() for row in _fields(v, f"{prefix}.{k}" if prefix else str(k))]
    if isinstance(obj, list) and obj and all(isinstance(x, dict) for x in obj):
        return [row for i, v in enumerate(obj) for row in _fields(v, f"{prefix}[{i}]")]
    return [(prefix or "(value)", _value(obj))]


def _json_table(path: Path) -> str:
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
        return f'<p class="warn">unreadable JSON: {html.escape(str(exc))}</p>'
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in _fields(doc))
    return f'<table class="fields">{rows}</table>'


def _markdown(text: str, anchors: dict[str, str]) -> str:
    """Notes rendered to HTML (raw HTML not passed through); headings one level down; an image
    becomes a link to its embedded figure, or its name if the figure is not in the page."""
    md = MarkdownIt("commonmark", {"html": False}).enable("table")

    def image(self, tokens, idx, options, env):
        tok = tokens[idx]
        src, alt = str(tok.attrGet("src") or ""), html.escape(tok.content or "")
        if src in anchors:
            return f'<a href="#{anchors[src]}">[figure: {alt or html.escape(src)}]</a>'
        return f"[image {html.escape(src)}: not in this folder]"

    md.add_render_rule("image", image)
    tokens = md.parse(text)
    for tok in tokens:
        if tok.type in ("heading_open", "heading_close"):
            tok.tag = f"h{min(int(tok.tag[1]) + 2, 6)}"
    return md.renderer.render(tokens, md.options, {})


def _scan(folder: Path) -> tuple[list[Path], list[str]]:
    """Candidate figures of this results folder, and what below it is left out (and why)."""
    candidates, skipped = [], []
    others = []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        what = next((w for pat, w in DATA_SUBFOLDERS.items() if fnmatch.fnmatch(sub.name, pat)), None)
        if sub.name in FIGURE_SUBFOLDERS:
            candidates += sorted(p for p in sub.iterdir() if p.suffix.lower() in (".png", ".gif"))
        elif what:
            skipped.append(f"{sub.name}/: {what}")
        elif sub.suffix.lower() not in (".png", ".gif"):
            others.append(sub.name)
    if others:
        names = ", ".join(f"{n}/" for n in others[:8]) + (f" and {len(others) - 8} more" if len(others) > 8 else "")
        skipped.append(f"subfolders not part of this results folder (report each on its own): {names}")
    candidates = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".png", ".gif")) + candidates
    return candidates, skipped


def write_report(folder: str | Path, title: str | None = None) -> Path:
    """Write ``folder/report.html`` describing the results in ``folder``.

    Parameters
    ----------
    folder : str or Path
        One results folder (of reconstruct, strain, cad-compare, the demo or an app).
    title : str, optional
        Page title; default ``pcstrain results: <folder name>``.

    Returns
    -------
    Path
        The page written.

    Raises
    ------
    InputError
        ``folder`` is not a directory or holds nothing to report.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a results folder (no such directory)")
    candidates, skipped = _scan(folder)
    figures, total = [], 0
    for p in candidates:
        kind, why = _figure_kind(p)
        rel = p.relative_to(folder).as_posix()
        if kind and total + p.stat().st_size > MAX_EMBEDDED_BYTES:
            kind, why = None, f"the page already holds {MAX_EMBEDDED_BYTES // 2 ** 20} MB of figures"
        if kind:
            figures.append((p, rel, kind))
            total += p.stat().st_size
        else:
            skipped.append(f"{rel}: {why}")
    tables = sorted(p for p in folder.glob("*.csv") if p.is_file())
    jsons = sorted((p for p in folder.glob("*.json") if p.is_file()), key=lambda p: (p.name != "settings.json", p.name))
    notes = sorted(p for p in folder.glob("*.md") if p.is_file())
    series = sorted(p.name for p in folder.glob("*.pvd")) + sorted(p.name for p in folder.glob("*.h5"))
    if not (figures or tables or jsons):
        raise InputError(f"{folder}: nothing to report (no figures, CSV tables or JSON files)")
    anchors = {rel: f"fig-{i}" for i, (_, rel, _) in enumerate(figures)}
    sections: list[tuple[str, str]] = []  # (heading, body)
    for md in notes:
        try:
            sections.append((md.name, _markdown(md.read_text(), anchors)))
        except (UnicodeDecodeError, OSError) as exc:
            sections.append((md.name, f'<p class="warn">unreadable: {html.escape(str(exc))}</p>'))
    if figures:
        figs = []
        for p, rel, kind in figures:
            data = base64.b64encode(p.read_bytes()).decode()
            figs.append(f'<figure id="{anchors[rel]}"><img alt="{html.escape(rel)}" src="data:image/{kind};base64,{data}">'
                        f"<figcaption>{html.escape(_caption(rel))} <code>{html.escape(rel)}</code></figcaption></figure>")
        sections.append(("Figures", "".join(figs)))
    for p in tables:
        try:
            body = _csv_summary(p)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError, ValueError, TypeError) as exc:
            body = f'<p class="warn">unreadable: {html.escape(str(exc))}</p>'
        sections.append((p.name, body))
    for p in jsons:
        sections.append(("Run settings (settings.json)" if p.name == "settings.json" else p.name, _json_table(p)))
    if series:
        sections.append(("Series for ParaView and HDF5", "<ul>" + "".join(f"<li>{html.escape(s)}</li>" for s in series) + "</ul>"))
    if skipped:
        sections.append(("Not shown", '<ul class="skipped">' + "".join(f"<li>{html.escape(s)}</li>" for s in skipped) + "</ul>"))
    ids = [f"s{i}" for i in range(len(sections))]
    nav = "<nav>" + " | ".join(f'<a href="#{i}">{html.escape(h)}</a>' for i, (h, _) in zip(ids, sections)) + "</nav>"
    body = [f"<h1>{html.escape(title or f'pcstrain results: {folder.name}')}</h1>"]
    body += [f'<p class="warn">{html.escape(w)}</p>' for w in _status(folder)]
    body += [nav] + [f'<h2 id="{i}">{html.escape(h)}</h2>{b}' for i, (h, b) in zip(ids, sections)]
    page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title or folder.name)}"
            f"</title><style>{_STYLE}</style></head><body>{''.join(body)}</body></html>")
    out = folder / "report.html"
    with atomic_open(out) as fh:
        fh.write(page)
    return out
