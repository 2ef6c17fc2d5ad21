"""Leaderboards from stored result rows: one row per method, the paper's columns.

A report reads rows and never recomputes a metric: it picks columns, averages scenes
(a dataset's figure is the mean over its scenes, as the anchors report it) and draws a
bootstrap interval over scenes. Means are over every scene of the table: an empty
reconstruction's row holds the empty scores (P = R = F = 0, Acc = Comp at the protocol's
cap, coverage 0) and so does a failed row (a crash), so neither is ever dropped; the
`scenes` column says how many were ok of how many and how many of those were empty, and
report.md lists why. Only a method with an ok row on every scene of its table is ranked
(bold best); the others are marked.
A table over fewer scenes than the split its rows were run on (one shard of a job
array, a run still going) says so in its title.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from metrics.table import DEPTH_PREFIX, OWN, keys, metrics_of, threshold_of
from reports.layout import LEADERBOARD_CSV, LEADERBOARD_MD, SCENES_CSV

# (header, row key, higher is better) of the metrics the leaderboard shows (metrics.table, paper's order)
COLUMNS = [(m.header, m.key, m.higher_is_better) for m in metrics_of(table="leaderboard") if m.kind != "resource"]
RESOURCES = metrics_of(kind="resource", table="leaderboard")  # s/scene (mean), peak MB (max)
# the leaderboard's 2D columns: each row's figure of the depth its `depth_from` names
BOARD_DEPTH_KEYS = keys("2d", "leaderboard")
# per scene: AbsRel on the pixels that every method scoring its own depth covers, their count
SHARED_KEYS = ("shared_abs_rel", "shared_pixels", "shared_methods")
CI_KEYS = keys(table="ci")  # the bootstrap interval goes with these
BOOTSTRAP_SAMPLES = 2000
CI_LEVEL = 0.95
GROUP = ["dataset", "key_frames", "protocol", "convention"]
PARTIAL_MARK = "†"  # a method that did not run every scene of its table: not ranked


def md_cell(text) -> str:
    """A value as one markdown table cell: no line breaks, '|' escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def scene_frame(rows: list[dict]) -> pd.DataFrame:
    """Rows as a DataFrame, their columns as stored (the same names as in metrics.json),
    missing ones added empty, sorted."""
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    for col in ("dataset", "key_frames", "protocol", "convention", "status", "error", "empty", "depth_from", "label",
                "l1_source", "shard"):
        if col not in df:
            df[col] = "" if col != "depth_from" else "none"
    df[GROUP] = df[GROUP].fillna("")
    depth_cols = [f"{p}{k}" for p in DEPTH_PREFIX.values() for k in BOARD_DEPTH_KEYS]
    numeric = [c[1] for c in COLUMNS if c[1] not in BOARD_DEPTH_KEYS] + depth_cols + list(SHARED_KEYS) + \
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
    """Percentile bootstrap interval of the mean over scenes: (low, high); NaN for none."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), size=(samples, len(v)))].mean(axis=1)
    a = (1 - level) / 2
    return float(np.quantile(means, a)), float(np.quantile(means, 1 - a))


def _depth_from(sources: pd.Series) -> str:
    s = set(sources.dropna())
    return s.pop() if len(s) == 1 else "mixed"


def leaderboard_frame(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (dataset, frame selection, protocol, convention, method): scene means of the paper's
    columns over ok scenes, seconds per scene (mean), peak memory (max), bootstrap CIs;
    `complete`: an ok row on every scene of the table (only those are ranked);
    `table_scenes` / `split_scenes`: scenes in the table / in the split the rows were run on;
    `shared_abs_rel` (scene mean) and `shared_pixels` (sum over those scenes): AbsRel on the
    pixels every own-depth method of a scene covers, where the rows have it."""
    out = []
    table_scenes = df.groupby(GROUP, sort=True)["scene"].nunique()
    split = df.groupby(GROUP, sort=True)["split_scenes"].max()
    for keys, g in df.groupby(GROUP + ["method"], sort=True):
        ok = g[g["status"] == "ok"]
        n_table = int(table_scenes[tuple(keys[:len(GROUP)])])
        n_split = split[tuple(keys[:len(GROUP)])]
        labels = ok["label"].dropna().unique() if len(ok) else g["label"].dropna().unique()
        r = dict(zip(GROUP + ["method"], keys))
        r["label"] = labels[0] if len(labels) == 1 else r["method"]
        empty = ok["empty"].fillna("").astype(str) != ""
        r["scenes"] = f"{len(ok)}/{len(g)}" + (f" ({int(empty.sum())} empty)" if empty.any() else "")
        r["n_ok"], r["n_failed"], r["n_empty"] = len(ok), len(g) - len(ok), int(empty.sum())
        r["complete"] = bool(ok["scene"].nunique() == n_table)
        r["table_scenes"] = n_table
        r["split_scenes"] = int(max(n_split, n_table)) if np.isfinite(n_split) else n_table
        r["shards"] = ",".join(sorted({s for s in g["shard"].dropna().astype(str) if s and s != "1/1"}))
        # every row counts: empty and failed ones hold an empty reconstruction's scores
        for _, key, _ in COLUMNS:
            vals = column(g, key).replace([np.inf, -np.inf], np.nan)
            r[key] = float(vals.mean()) if vals.notna().any() else float("nan")
        for key in curve_columns(g):  # the threshold curve, scene means as the 5 cm columns
            vals = g[key].replace([np.inf, -np.inf], np.nan)
            r[key] = float(vals.mean()) if vals.notna().any() else float("nan")
        for key in CI_KEYS:
            r[f"{key}_ci_low"], r[f"{key}_ci_high"] = bootstrap_ci(column(g, key).to_numpy())
        r["depth_from"] = _depth_from(ok["depth_from"]) if len(ok) else "none"
        # AbsRel on the pixels every own-depth method of a scene covers (bench.shared_depth)
        shared = ok["shared_abs_rel"].replace([np.inf, -np.inf], np.nan)
        r["shared_abs_rel"] = float(shared.mean()) if shared.notna().any() else float("nan")
        r["shared_pixels"] = int(ok.loc[shared.notna(), "shared_pixels"].sum()) if shared.notna().any() else 0
        for res in RESOURCES:
            vals = ok[res.key]
            r[_board_key(res)] = float(getattr(vals, res.aggregate)()) if vals.notna().any() else float("nan")
        out.append(r)
    return pd.DataFrame(out)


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


def markdown_tables(board: pd.DataFrame) -> str:
    """Markdown: one table per (dataset, frame selection, protocol, convention), titled by them, the best
    value of each column in bold, the source of the 2D columns in `depth from`."""
    parts = []
    any_partial = False
    for keys, g in board.groupby(GROUP, sort=True):
        dataset, frames, protocol, convention = keys
        n_table = int(g["table_scenes"].max()) if "table_scenes" in g else 0
        n_split = int(g["split_scenes"].max()) if "split_scenes" in g else 0
        shards = sorted({s for v in g.get("shards", pd.Series(dtype=str)).fillna("") for s in str(v).split(",") if s})
        scope = ""
        if n_split > n_table:
            scope = (f" - **partial: {n_table} of the split's {n_split} scenes**"
                     + (f" (shard {', '.join(shards)})" if shards else "") + "; `reconbench report` merges the rest")
        parts.append(
            f"**{md_cell(dataset or 'dataset ?')}**{f' ({md_cell(frames)})' if frames else ''} - mesh protocol "
            f"`{protocol}`, depth convention `{convention}` "
            f"({'AbsRel/SqRel over the prediction, as printed in the supplement' if convention == 'supplement' else 'AbsRel/SqRel over the ground truth, as Atlas code'})"
            f"{scope}\n"
        )
        complete = g["complete"] if "complete" in g else pd.Series(True, index=g.index)
        ranked = g[complete.astype(bool)]
        best = {}
        for _, key, higher in COLUMNS:
            vals = ranked[key].replace([np.inf, -np.inf], np.nan)
            if vals.notna().any():
                best[key] = vals.max() if higher else vals.min()
        # a resource column no row has (GPU MB on a CPU run) is left out
        resources = [m for m in RESOURCES if _board_key(m) in g and g[_board_key(m)].notna().any() or m.key == "seconds"]
        header = ["method"] + [h for h, _, _ in COLUMNS] + ["depth from", "scenes"] + [m.header for m in resources]
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for i, r in g.iterrows():
            ranks = bool(complete[i])
            any_partial |= not ranks
            cells = [md_cell(r["label"])]
            for _, key, _ in COLUMNS:
                c = _fmt(r[key])
                cells.append(f"**{c}**" if ranks and key in best and r[key] == best[key] else c)
            cells += [md_cell(r["depth_from"]), r["scenes"] + ("" if ranks else f" {PARTIAL_MARK}")]
            cells += [_fmt(r[_board_key(m)], 1 if m.unit == "s" else 0) for m in resources]
            lines.append("| " + " | ".join(cells) + " |")
        parts.append("\n".join(lines) + "\n")
    parts.append(
        "`depth from`: the 2D columns score the method's own depth maps (`own`) or depth rendered from its "
        "mesh at the GT cameras (`mesh`, the paper's depth after fusion); `Cov` is the share of valid GT pixels "
        "that depth covers, the pixels AbsRel and the other 2D columns are averaged over (a filtered stereo "
        "depth covers fewer than a dense one). Means over every scene of the table: an empty reconstruction "
        "(no output, an empty mesh, no point left under the protocol) scores Prec = Recall = F-score = 0, Acc = "
        "Comp at the protocol's cap (1 m) and Cov 0, and a failed scene (a crash) counts the same way "
        "(`scenes` = ok/total, with how many of the ok ones were empty; report.md says why); best per column "
        f"in bold, among the methods with an ok row on every scene of the table; {int(CI_LEVEL * 100)} % bootstrap intervals over scenes for F-score and AbsRel are in "
        "leaderboard.csv.\n"
    )
    if any_partial:
        parts.append(f"{PARTIAL_MARK}: not every scene of the table ran, or some failed: not ranked (a failed "
                     "scene counts in its means as an empty reconstruction).\n")
    return "\n".join(parts)


def write_leaderboard(rows: list[dict], out) -> tuple[pd.DataFrame, pd.DataFrame, str]:
    """OUT/leaderboard.md, OUT/leaderboard.csv and OUT/scenes.csv from scene rows.
    Returns (scene frame, leaderboard frame, markdown)."""
    from pathlib import Path

    from reports.io import write_text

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
