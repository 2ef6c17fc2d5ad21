"""Leaderboards from stored result rows: one row per method, the paper's columns.

A report reads rows and never recomputes a metric: it picks columns, averages scenes
(a dataset's figure is the mean over its scenes, as the anchors report it) and draws a
bootstrap interval over scenes, all by the one rule of reports.means (a failed or empty
scene counts as the empty reconstruction; a metric undefined on a scene is left out and
the cell says over how many scenes; bold only among methods with an ok row on every
scene), printed under every table. The `scenes` column says how many were ok of how
many and how many of those were empty, and report.md lists why; an unranked method is
marked.
A table over fewer scenes than the split its rows were run on (one shard of a job
array, a run still going) says so in its title.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from metrics.table import DEPTH_PREFIX, OWN, keys, metrics_of, threshold_of
from reports import means
from store.files import write_text
from store.layout import LEADERBOARD_CSV, LEADERBOARD_MD, SCENES_CSV
from store.row import OK, normalise
from store.shared_depth import SHARED_COLUMNS

# (header, row key, higher is better) of the metrics the leaderboard shows (metrics.table, paper's order)
COLUMNS = [(m.header, m.key, m.higher_is_better) for m in metrics_of(table="leaderboard") if m.kind != "resource"]
RESOURCES = metrics_of(kind="resource", table="leaderboard")  # s/scene (mean), peak MB (max)
# the leaderboard's 2D columns: each row's figure of the depth its `depth_from` names
BOARD_DEPTH_KEYS = keys("2d", "leaderboard")
CI_KEYS = keys(table="ci")  # the bootstrap interval goes with these
BOOTSTRAP_SAMPLES = 2000
CI_LEVEL = 0.95
GROUP = ["dataset", "key_frames", "protocol", "convention"]
PARTIAL_MARK = "†"  # a method that did not run every scene of its table: not ranked


def md_cell(text) -> str:
    """A value as one markdown table cell: no line breaks, '|' escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def scene_frame(rows: list[dict]) -> pd.DataFrame:
    """Rows (store.results.load_rows, or rows as the runner returns them) as a DataFrame,
    their columns as stored (the same names as in metrics.json) with the row type's
    defaults (store.row.normalise), numeric columns no row has added empty, sorted."""
    df = pd.DataFrame([normalise(r) for r in rows])
    if df.empty:
        return df
    depth_cols = [f"{p}{k}" for p in DEPTH_PREFIX.values() for k in BOARD_DEPTH_KEYS]
    numeric = [c[1] for c in COLUMNS if c[1] not in BOARD_DEPTH_KEYS] + depth_cols + list(SHARED_COLUMNS) + \
        list(keys("resource")) + ["split_scenes"]
    numeric += [c for c in df.columns if threshold_of(c)]  # the threshold curve: fscore_2cm, ...
    for key in numeric:
        if key not in df:
            df[key] = np.nan
        df[key] = pd.to_numeric(df[key], errors="coerce")
    return df.sort_values(GROUP + ["method", "scene"]).reset_index(drop=True)


def scored_depth(df: pd.DataFrame, key: str) -> pd.Series:
    """Per scene row, the 2D figure `key` (abs_rel, ...) of the depth its `depth_from`
    names: own_<key> (its own depth maps) for 'own', else mesh_<key> (rendered
    from its mesh). A report picks the column; the row keeps both."""
    own, mesh = (df.get(f"{DEPTH_PREFIX[d]}{key}", np.nan) for d in (OWN, "mesh"))
    use_own = df["depth_from"].fillna("none") == OWN
    return pd.Series(np.where(use_own, own, mesh), index=df.index, dtype=np.float64)


def column(df: pd.DataFrame, key: str) -> pd.Series:
    """A leaderboard column of scene rows: the scored depth's figure for a 2D key, else the stored column."""
    return scored_depth(df, key) if key in BOARD_DEPTH_KEYS else df[key]


def bootstrap_ci(values: np.ndarray, samples: int = BOOTSTRAP_SAMPLES, level: float = CI_LEVEL, seed: int = 0):
    """Percentile bootstrap interval of the scene mean (reports.means): (low, high); NaN for none."""
    return means.bootstrap_ci(values, samples, level, seed)


def _depth_from(sources: pd.Series) -> str:
    s = set(sources.dropna())
    return s.pop() if len(s) == 1 else "mixed"


def leaderboard_frame(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (dataset, frame selection, protocol, convention, method): scene means of the paper's
    columns (reports.means: every scene counts; `<key>_n`: the scenes a metric is defined on),
    seconds per scene (mean), peak memory (max) over the ok scenes, bootstrap CIs;
    `complete`: an ok row on every scene of the table (only those are ranked);
    `table_scenes` / `split_scenes`: scenes in the table / in the split the rows were run on;
    `shared_abs_rel` (scene mean) and `shared_pixels` (sum over those scenes): AbsRel on the
    pixels every own-depth method of a scene covers, where the rows have it."""
    out = []
    for table_keys, table in df.groupby(GROUP, sort=True):
        ranked = means.ranked(table)
        n_table = int(table["scene"].nunique())
        n_split = table["split_scenes"].max()
        for method, g in table.groupby("method", sort=True):
            r = dict(zip(GROUP + ["method"], (*table_keys, method)))
            r.update(_scene_counts(g, method in ranked, n_table, n_split))
            r.update(_scene_means(g))
            out.append(r)
    return pd.DataFrame(out)


def _scene_counts(g: pd.DataFrame, complete: bool, n_table: int, n_split: float) -> dict:
    """A method's label and scene counts in one table (ok, failed, empty, the table's, the split's, shards)."""
    ok = g[g["status"] == OK]
    labels = ok["label"].dropna().unique() if len(ok) else g["label"].dropna().unique()
    empty = ok["empty"].fillna("").astype(str) != ""
    return {"label": labels[0] if len(labels) == 1 else g["method"].iloc[0],
            "scenes": f"{len(ok)}/{len(g)}" + (f" ({int(empty.sum())} empty)" if empty.any() else ""),
            "n_ok": len(ok), "n_failed": len(g) - len(ok), "n_empty": int(empty.sum()), "complete": complete,
            "table_scenes": n_table, "split_scenes": int(max(n_split, n_table)) if np.isfinite(n_split) else n_table,
            "shards": ",".join(sorted({s for s in g["shard"].dropna().astype(str) if s and s != "1/1"})),
            "depth_from": _depth_from(ok["depth_from"]) if len(ok) else "none"}


def _scene_means(g: pd.DataFrame) -> dict:
    """A method's figures in one table: every scene row counts (reports.means)."""
    r = {}
    for _, key, _ in COLUMNS:
        m = means.scene_mean(column(g, key))
        r[key], r[f"{key}_n"] = m.value, m.scenes
    for key in curve_columns(g):  # the threshold curve, scene means as the 5 cm columns
        r[key] = means.scene_mean(g[key]).value
    for key in CI_KEYS:
        r[f"{key}_ci_low"], r[f"{key}_ci_high"] = bootstrap_ci(column(g, key).to_numpy())
    # AbsRel on the pixels every own-depth method of a scene covers (store.shared_depth): ok rows only take part
    ok = g[g["status"] == OK]
    shared = means.scene_mean(ok["shared_abs_rel"])
    r["shared_abs_rel"] = shared.value
    r["shared_pixels"] = int(ok.loc[np.isfinite(means.defined(ok["shared_abs_rel"])), "shared_pixels"].sum())
    for res in RESOURCES:
        vals = ok[res.key]
        r[_board_key(res)] = float(getattr(vals, res.aggregate)()) if vals.notna().any() else float("nan")
    return r


def curve_columns(df: pd.DataFrame, key: str | None = None) -> list[str]:
    """The threshold-curve columns of a frame (of metric `key` only), by threshold."""
    cols = [(threshold_of(c), c) for c in df.columns if threshold_of(c)]
    return [c for (k, t), c in sorted(cols, key=lambda x: (x[0][0], x[0][1])) if key is None or k == key]


def _board_key(metric) -> str:
    # leaderboard.csv's names of the resource columns (seconds is a mean per scene)
    return "seconds_per_scene" if metric.key == "seconds" else metric.key


def _fmt(v: float, digits: int = 3) -> str:
    if v is None or not np.isfinite(v):
        return "-" if v is None or np.isnan(v) else "inf"
    return f"{v:.{digits}f}"


def _table_title(g: pd.DataFrame, dataset: str, frames: str, protocol: str, convention: str) -> str:
    """A table's title: its dataset, frame selection, protocol and convention, and its scope when partial."""
    n_table = int(g["table_scenes"].max()) if "table_scenes" in g else 0
    n_split = int(g["split_scenes"].max()) if "split_scenes" in g else 0
    shards = sorted({s for v in g.get("shards", pd.Series(dtype=str)).fillna("") for s in str(v).split(",") if s})
    scope = ""
    if n_split > n_table:
        scope = (f" - **partial: {n_table} of the split's {n_split} scenes**"
                 + (f" (shard {', '.join(shards)})" if shards else "") + "; `reconbench report` merges the rest")
    return (f"**{md_cell(dataset or 'dataset ?')}**{f' ({md_cell(frames)})' if frames else ''} - mesh protocol "
            f"`{protocol}`, depth convention `{convention}` "
            f"({'AbsRel/SqRel over the prediction, as printed in the supplement' if convention == 'supplement' else 'AbsRel/SqRel over the ground truth, as Atlas code'})"
            f"{scope}\n")


def _table(g: pd.DataFrame) -> str:
    """One table's markdown: a line per method, the best of each column bold among the ranked (reports.means)."""
    complete = g["complete"].astype(bool) if "complete" in g else pd.Series(True, index=g.index)
    ranked = set(g.index[complete])
    best = {key: means.best(g[key].to_dict(), ranked, higher) for _, key, higher in COLUMNS}
    # a resource column no row has (GPU MB on a CPU run) is left out
    resources = [m for m in RESOURCES if _board_key(m) in g and g[_board_key(m)].notna().any() or m.key == "seconds"]
    header = ["method"] + [h for h, _, _ in COLUMNS] + ["depth from", "scenes"] + [m.header for m in resources]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for i, r in g.iterrows():
        cells = [md_cell(r["label"])]
        for _, key, _ in COLUMNS:
            n = r.get(f"{key}_n", r["n_ok"] + r["n_failed"])
            c = means.Mean(r[key], int(n), int(r["n_ok"] + r["n_failed"])).cell(_fmt)
            cells.append(f"**{c}**" if i in ranked and best[key] is not None and r[key] == best[key] else c)
        cells += [md_cell(r["depth_from"]), r["scenes"] + ("" if i in ranked else f" {PARTIAL_MARK}")]
        cells += [_fmt(r[_board_key(m)], 1 if m.unit == "s" else 0) for m in resources]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\n" + means.RULE + "\n"


def markdown_tables(board: pd.DataFrame) -> str:
    """Markdown: one table per (dataset, frame selection, protocol, convention), titled by them, the best
    value of each column in bold, the source of the 2D columns in `depth from`, the averaging rule under each."""
    parts = []
    for keys, g in board.groupby(GROUP, sort=True):
        parts += [_table_title(g, *keys), _table(g)]
    parts.append(
        "`depth from`: the 2D columns score the method's own depth maps (`own`) or depth rendered from its "
        "mesh at the GT cameras (`mesh`, the paper's depth after fusion); `Cov` is the share of valid GT pixels "
        "that depth covers, the pixels AbsRel and the other 2D columns are averaged over (a filtered stereo "
        "depth covers fewer than a dense one). An empty reconstruction is no output, an empty mesh or no point "
        "left under the protocol (`scenes` = ok/total, with how many of the ok ones were empty; report.md says "
        f"why); {int(CI_LEVEL * 100)} % bootstrap intervals over scenes for F-score and AbsRel are in "
        "leaderboard.csv.\n"
    )
    if "complete" in board and not board["complete"].astype(bool).all():
        parts.append(f"{PARTIAL_MARK}: not every scene of the table ran, or some failed: not ranked (a failed "
                     "scene counts in its means as an empty reconstruction).\n")
    return "\n".join(parts)


def write_leaderboard(rows: list[dict], out) -> tuple[pd.DataFrame, pd.DataFrame, str]:
    """OUT/leaderboard.md, OUT/leaderboard.csv and OUT/scenes.csv from scene rows.
    Returns (scene frame, leaderboard frame, markdown)."""
    from pathlib import Path

    out = Path(out)
    df = scene_frame(rows)
    if df.empty:
        md = "No results yet.\n"
        write_text(out / LEADERBOARD_MD, md)
        return df, pd.DataFrame(), md
    board = leaderboard_frame(df)
    md = markdown_tables(board)
    write_text(out / LEADERBOARD_MD, "# Leaderboard\n\n" + md)
    write_text(out / LEADERBOARD_CSV, board.to_csv(index=False))
    write_text(out / SCENES_CSV, df.drop(columns=["result_dir"], errors="ignore").to_csv(index=False))
    return df, board, md
