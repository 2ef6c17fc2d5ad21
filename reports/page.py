"""OUT/report.md and OUT/report.html: the leaderboard, the intervals, failures and notes,
the plots and pictures, and links to each scene's meshes, built from the stored rows only
(`reconbench report OUT` rebuilds them at any time)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from reports.html import markdown_page
from reports import means
from reports.leaderboard import CI_LEVEL, md_cell, write_leaderboard
from reports.plots import make_plots
from reports.viewer import views_html
from store.files import write_text
from store.layout import REPORT_HTML, REPORT_MD
from store.results import load_rows
from store.row import OK


def _ci_table(board: pd.DataFrame) -> str:
    """The scene means of F-score and AbsRel with their bootstrap intervals, by the rule of reports.means."""
    lines = [f"| method | dataset | F-score | {int(CI_LEVEL * 100)} % CI | AbsRel | {int(CI_LEVEL * 100)} % CI |",
             "|---|---|---|---|---|---|"]

    def f(v):
        return "-" if not np.isfinite(v) else f"{v:.3f}"

    for _, r in board.iterrows():
        n = int(r["n_ok"] + r["n_failed"])
        mean = {k: means.Mean(r[k], int(r.get(f"{k}_n", n)), n).cell(f) for k in ("fscore", "abs_rel")}
        lines.append(f"| {md_cell(r['label'])} | {md_cell(r['dataset'])} | {mean['fscore']} | [{f(r['fscore_ci_low'])}, "
                     f"{f(r['fscore_ci_high'])}] | {mean['abs_rel']} | [{f(r['abs_rel_ci_low'])}, {f(r['abs_rel_ci_high'])}] |")
    return "\n".join(lines) + "\n\n" + means.RULE + "\n"


def _notes(df: pd.DataFrame) -> list[str]:
    out = []
    if "notes" in df:
        for (m, n), g in df[df["notes"].fillna("") != ""].groupby(["method", "notes"]):
            out.append(f"{m} ({len(g)} scene{'s' * (len(g) > 1)}): {n}")
    return out


def _link(path, out: Path) -> str:
    rel = Path(os.path.relpath(path, out)).as_posix()
    return f"[{Path(path).name}]({rel})"


def meshes_markdown(scenes: dict, out: Path) -> str:
    """Per scene, a table of each method's mesh and its error-coloured PLYs (links relative
    to `out`)."""
    parts = []
    for scene, info in scenes.items():
        if not info["meshes"]:
            continue
        lines = [f"**{scene}**\n", "| method | mesh | accuracy (mesh coloured by distance to GT) | "
                 "completeness (GT coloured by distance to mesh) |", "|---|---|---|---|"]
        for method, m in info["meshes"].items():
            lines.append(f"| {method} | {_link(m['mesh'], out)} | {_link(m['accuracy'], out)} | "
                         f"{_link(m['completeness'], out)} |")
        parts.append("\n".join(lines) + "\n")
    return "\n".join(parts)


def pictures_markdown(figures: list[tuple[str, Path]], scenes: dict, out: Path) -> str:
    """The `## Plots` section (every figure, paths relative to `out`) and the `## Meshes`
    section (links to each scene's meshes and error-coloured PLYs) of a report page."""
    parts = []
    if figures:
        parts.append("## Plots\n")
        parts += [f"### {title}\n\n![{title}]({Path(os.path.relpath(path, out)).as_posix()})\n"
                  for title, path in figures]
    meshes = meshes_markdown(scenes, out)
    if meshes:
        parts += ["## Meshes\n", "PLY files with vertex colours (MeshLab, Blender, Open3D open them); the error "
                  "colours share the pictures' colour bar.\n", meshes]
    return "\n".join(parts)


def write_report(out: str | os.PathLike, *more: str | os.PathLike, renderer: str = "raycast",
                 skipped: list[str] | None = None, pictures: bool = True) -> dict:
    """Write leaderboard.md/.csv, scenes.csv, plots/, report.md and report.html under `out`
    from the rows stored in `out` and in `more` (other shards' folders). pictures=False
    leaves out the depth and mesh pictures (charts only). Returns {'leaderboard_md',
    'figures', 'scenes', 'notes', 'rows'}."""
    out = Path(out)
    rows = load_rows(out, *more)
    df, board, md = write_leaderboard(rows, out)
    plots = (make_plots(df, out, renderer=renderer, more=[Path(m) for m in more], pictures=pictures) if len(df)
             else {"figures": [], "notes": [], "scenes": {}})
    parts = ["# reconbench report\n", f"{len(rows)} scene rows from {', '.join(str(p) for p in (out, *more))}.\n",
             "## Leaderboard\n", md]
    if len(board):
        parts += ["## Confidence intervals\n",
                  f"Percentile bootstrap over scenes ({int(CI_LEVEL * 100)} %), of the scene mean.\n", _ci_table(board)]
    failed = df[df["status"] != OK] if len(df) else df
    if skipped:
        parts.append("## Methods not run\n")
        parts += [f"- skipped {line}" for line in skipped] + [""]
    empty = df[(df["status"] == OK) & (df["empty"].fillna("").astype(str) != "")] if len(df) else df
    if len(empty):
        parts.append("## Empty reconstructions\n")
        parts.append("Scored as empty (Prec = Recall = F-score = 0, Acc = Comp at the protocol's cap), counted in "
                     "the means:\n")
        parts += [f"- {r['method']} on {r['scene']}: {r['empty']}" for _, r in empty.iterrows()] + [""]
    if len(failed):
        parts.append("## Failed scenes\n")
        parts += [f"- {r['method']} on {r['scene']}: {r.get('error', '')}" for _, r in failed.iterrows()] + [""]
    notes = (_notes(df) if len(df) else []) + plots["notes"]
    if notes:
        parts.append("## Notes\n")
        parts += [f"- {n}" for n in notes] + [""]
    pictures_md = pictures_markdown(plots["figures"], plots["scenes"], out)
    if pictures_md:
        parts.append(pictures_md)
    parts.append("Per scene: scenes.csv. Per method and scene: `<method>/<scene>/metrics.json` (with frames.csv).\n")
    views = {scene: info["view"] for scene, info in plots["scenes"].items() if info.get("view")}
    if views:
        parts.append("## 3D views\n")
        parts.append("report.html shows each scene in 3D: every method's mesh coloured by its accuracy beside the GT "
                     "coloured by its completeness, one camera for all (data: "
                     + ", ".join(_link(p, out) for p in views.values()) + ").\n")
    text = "\n".join(parts)
    write_text(out / REPORT_MD, text)
    write_text(out / REPORT_HTML, markdown_page(text, "reconbench report", views_html(views, out)))
    return {"leaderboard_md": md, "figures": plots["figures"], "scenes": plots["scenes"], "notes": notes, "rows": rows}
