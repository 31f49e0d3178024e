"""One self-contained HTML page indexing every figure, table and setting of a results folder.

Figures (PNG, GIF) are embedded, so the page can be mailed or archived alone; tables
are summarised (points per frame, mean strain per frame, the head of any other CSV);
JSON files (calibration, reports, settings) are shown in full. A folder left by an
interrupted run is recognised and said to be incomplete, never presented as a result.
"""
from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import pandas as pd

from pcstrain.errors import InputError
from pcstrain.io.atomic import atomic_open

_STYLE = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
          "table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
          "img{max-width:100%;border:1px solid #ddd}figure{display:inline-block;margin:6px;max-width:48%;vertical-align:top}"
          "pre{background:#f6f6f6;padding:8px;overflow-x:auto;font-size:12px}.warn{color:#a00;font-weight:bold}")


def _status(folder: Path) -> list[str]:
    """Warnings about a run that did not finish."""
    out = []
    frames = sorted((folder / "frames").glob("frame_*.npz")) if (folder / "frames").is_dir() else []
    if frames and not (folder / "points.csv").exists():
        out.append(f"incomplete run: {len(frames)} frame files in {folder / 'frames'} but no points.csv "
                   f"(rerun pcstrain reconstruct with the same arguments to resume)")
    parts = sorted(p.name for p in folder.rglob(".*.part*"))
    if parts:
        out.append(f"{len(parts)} unfinished temporary files (an interrupted write): {', '.join(parts[:3])}")
    return out


def _table(df: pd.DataFrame) -> str:
    return df.to_html(index=False, float_format=lambda v: f"{v:.6g}", na_rep="", border=0)


def _csv_summary(path: Path) -> str:
    df = pd.read_csv(path)
    if {"frame", "id"} <= set(df.columns):
        strain_cols = [c for c in df.columns if c.startswith("e_")]
        agg = {"id": "count"}
        if "valid" in df.columns:
            agg["valid"] = "sum"
        agg.update({c: "mean" for c in strain_cols})
        per = df.groupby("frame").agg(agg).reset_index().rename(columns={"id": "points", "valid": "valid points"})
        per = per.rename(columns={c: f"mean {c}" for c in strain_cols})
        return _table(per)
    return _table(df.head(20)) + (f"<p>first 20 of {len(df)} rows</p>" if len(df) > 20 else "")


def write_report(folder: str | Path, title: str | None = None) -> Path:
    """Write ``folder/report.html`` describing everything in ``folder``; returns its path."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a results folder (no such directory)")
    figures = sorted(p for p in folder.rglob("*") if p.suffix.lower() in (".png", ".gif") and "images" not in p.parts)
    tables = sorted(p for p in folder.glob("*.csv"))
    settings = sorted(p for p in folder.glob("*.json"))
    notes = sorted(p for p in folder.glob("*.md"))
    series = sorted(p.name for p in folder.glob("*.pvd")) + sorted(p.name for p in folder.glob("*.h5"))
    if not (figures or tables or settings):
        raise InputError(f"{folder}: nothing to report (no figures, CSV tables or JSON files)")
    body = [f"<h1>{html.escape(title or f'pcstrain results: {folder.name}')}</h1>"]
    body += [f'<p class="warn">{html.escape(w)}</p>' for w in _status(folder)]
    for md in notes:
        body.append(f"<h2>{html.escape(md.name)}</h2><pre>{html.escape(md.read_text())}</pre>")
    if figures:
        body.append("<h2>Figures</h2>")
        for p in figures:
            mime = "gif" if p.suffix.lower() == ".gif" else "png"
            data = base64.b64encode(p.read_bytes()).decode()
            rel = html.escape(str(p.relative_to(folder)))
            body.append(f'<figure><img alt="{rel}" src="data:image/{mime};base64,{data}"><figcaption>{rel}</figcaption></figure>')
    for p in tables:
        try:
            body.append(f"<h2>{html.escape(p.name)}</h2>{_csv_summary(p)}")
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
            body.append(f'<h2>{html.escape(p.name)}</h2><p class="warn">unreadable: {html.escape(str(exc))}</p>')
    for p in settings:
        try:
            text = json.dumps(json.loads(p.read_text()), indent=2)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            text = f"unreadable JSON: {exc}"
        body.append(f"<h2>{html.escape(p.name)}</h2><pre>{html.escape(text)}</pre>")
    if series:
        body.append("<h2>Series for ParaView and HDF5</h2><ul>" + "".join(f"<li>{html.escape(s)}</li>" for s in series) + "</ul>")
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(folder.name)}</title>"
            f"<style>{_STYLE}</style></head><body>{''.join(body)}</body></html>")
    out = folder / "report.html"
    with atomic_open(out) as fh:
        fh.write(page)
    return out
