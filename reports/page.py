"""OUT/report.md: the leaderboard, the intervals, failures and notes, and the plots, built
from the stored rows only (`reconbench report OUT` rebuilds it at any time)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from reports.io import load_rows, write_text
from reports.leaderboard import CI_LEVEL, md_cell, write_leaderboard
from reports.plots import make_plots


def _ci_table(board: pd.DataFrame) -> str:
    lines = [f"| method | dataset | F-score | {int(CI_LEVEL * 100)} % CI | AbsRel | {int(CI_LEVEL * 100)} % CI |",
             "|---|---|---|---|---|---|"]
    for _, r in board.iterrows():
        def f(v):
            return "-" if not np.isfinite(v) else f"{v:.3f}"
        lines.append(f"| {md_cell(r['label'])} | {md_cell(r['dataset'])} | {f(r['fscore'])} | [{f(r['fscore_ci_low'])}, "
                     f"{f(r['fscore_ci_high'])}] | {f(r['abs_rel'])} | [{f(r['abs_rel_ci_low'])}, {f(r['abs_rel_ci_high'])}] |")
    return "\n".join(lines) + "\n"


def _notes(df: pd.DataFrame) -> list[str]:
    out = []
    if "notes" in df:
        for (m, n), g in df[df["notes"].fillna("") != ""].groupby(["method", "notes"]):
            out.append(f"{m} ({len(g)} scene{'s' * (len(g) > 1)}): {n}")
    return out


def write_report(out: str | os.PathLike, *more: str | os.PathLike, renderer: str = "raycast",
                 skipped: list[str] | None = None) -> dict:
    """Write leaderboard.md/.csv, scenes.csv, plots/ and report.md under `out` from the rows
    stored in `out` and in `more` (other shards' folders). Returns {'leaderboard_md',
    'figures', 'rows'}."""
    out = Path(out)
    rows = load_rows(out, *more)
    df, board, md = write_leaderboard(rows, out)
    plots = make_plots(df, out, renderer=renderer, more=[Path(m) for m in more]) if len(df) else {"figures": [], "notes": []}
    parts = ["# reconbench report\n", f"{len(rows)} scene rows from {', '.join(str(p) for p in (out, *more))}.\n",
             "## Leaderboard\n", md]
    if len(board):
        parts += ["## Confidence intervals\n",
                  f"Percentile bootstrap over scenes ({int(CI_LEVEL * 100)} %), of the scene mean.\n", _ci_table(board)]
    failed = df[df["status"] != "ok"] if len(df) else df
    if skipped:
        parts.append("## Methods not run\n")
        parts += [f"- skipped {line}" for line in skipped] + [""]
    if len(failed):
        parts.append("## Failed scenes\n")
        parts += [f"- {r['method']} on {r['scene']}: {r.get('error', '')}" for _, r in failed.iterrows()] + [""]
    notes = (_notes(df) if len(df) else []) + plots["notes"]
    if notes:
        parts.append("## Notes\n")
        parts += [f"- {n}" for n in notes] + [""]
    if plots["figures"]:
        parts.append("## Plots\n")
        for title, path in plots["figures"]:
            parts.append(f"### {title}\n\n![{title}]({Path(path).relative_to(out).as_posix()})\n")
    parts.append("Per scene: scenes.csv. Per method and scene: <method>/<scene>/metrics.json (with frames.csv).\n")
    write_text(out / "report.md", "\n".join(parts))
    return {"leaderboard_md": md, "figures": plots["figures"], "rows": rows}
