"""The paper's tables from stored rows: the main comparison (Table 1), the PosedConv,
depth-fusion and overlap-mask ablations, the merged ablation (supplement) and depth before
vs after fusion, each beside the paper's ScanNet figures, and a verdict on each of the
paper's claims for this run (`reconbench paper`).

The paper's figures are those of docs/paper-readings.md (ScanNet test, 100 scenes, Atlas's
protocol). They are printed for reference only, in grey, labelled as the paper's: they
come from another dataset, at another scale of network and training.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from metrics.table import DEPTH_PREFIX, OWN, keys, metrics_of
from store.row import OK
from reports import means as averaging
from reports.leaderboard import column, scene_frame

# --------------------------------------------------------------------------- the paper's figures
PAPER_SOURCE = "VolumeFusion paper, ScanNet test (100 scenes)"

# Table 1: method -> {metric key: value}
PAPER_MAIN = {
    "COLMAP": dict(abs_rel=.137, abs_diff=.264, sq_rel=.138, rmse=.502, l1=.599, acc=.069, comp=.135, fscore=.558),
    "MVDepthNet": dict(abs_rel=.098, abs_diff=.191, sq_rel=.061, rmse=.293, l1=.518, acc=.040, comp=.240, fscore=.329),
    "GPMVS": dict(abs_rel=.130, abs_diff=.239, sq_rel=.339, rmse=.472, l1=.475, acc=.031, comp=.879, fscore=.304),
    "DPSNet": dict(abs_rel=.087, abs_diff=.158, sq_rel=.035, rmse=.232, l1=.421, acc=.045, comp=.284, fscore=.344),
    "Atlas": dict(abs_rel=.061, abs_diff=.120, sq_rel=.042, rmse=.248, l1=.162, acc=.065, comp=.130, fscore=.499),
    "VolumeFusion": dict(abs_rel=.049, abs_diff=.084, sq_rel=.021, rmse=.164, l1=.141, acc=.038, comp=.125, fscore=.508),
}
_VF = PAPER_MAIN["VolumeFusion"]
_FULL = {k: _VF[k] for k in ("abs_rel", "rmse", "l1", "fscore")}

# --------------------------------------------------------------------------- methods and tables
MAIN_METHODS = ["colmap", "planesweep-tsdf", "vf-stage1-tsdf", "atlas", "volumefusion"]
ORACLE = "gt-tsdf"  # GT depth fused: the ceiling of the protocol, shown under the main table
VARIANTS = ["volumefusion:conv3d", "volumefusion:rot-interp", "volumefusion:no-mask", "volumefusion:no-depth"]
PAPER_METHODS = MAIN_METHODS + VARIANTS + [ORACLE]

HEADERS = {m.key: m.header for m in metrics_of(table="paper")}  # Table 1's columns (metrics.table)
HIGHER_IS_BETTER = {m.key for m in metrics_of(table="paper") if m.higher_is_better}


@dataclass(frozen=True)
class AblationRow:
    label: str  # the paper's row name
    method: str  # our method that plays it
    paper: dict  # the paper's figures of that row
    marks: tuple = ()  # merged table: (depth fusion, Conv, PosedConv, overlap mask)


@dataclass(frozen=True)
class Ablation:
    title: str
    columns: tuple
    rows: tuple
    note: str = ""


ABLATIONS = (
    Ablation("PosedConv ablation (supplement; main text without Rot interp)", ("abs_rel", "rmse", "l1", "fscore"), (
        AblationRow("3D Conv", "volumefusion:conv3d", dict(abs_rel=.058, rmse=.231, l1=.166, fscore=.460)),
        AblationRow("Rot interp", "volumefusion:rot-interp", dict(abs_rel=.056, rmse=.223, l1=.159, fscore=.487)),
        AblationRow("PosedConv (Disc K Rot)", "volumefusion", _FULL),
    )),
    Ablation("Depth-fusion ablation", ("rmse", "l1"), (
        AblationRow("Single stage (Atlas)", "atlas", dict(rmse=.248, l1=.162)),
        AblationRow("w/o depth", "volumefusion:no-depth", dict(rmse=.236, l1=.159)),
        AblationRow("Two stage (ours)", "volumefusion", dict(rmse=.164, l1=.141)),
    )),
    Ablation("Overlap-mask ablation", ("abs_rel", "rmse", "l1", "fscore"), (
        AblationRow("w/o overlap mask", "volumefusion:no-mask", dict(abs_rel=.060, rmse=.238, l1=.162, fscore=.475)),
        AblationRow("w/ overlap mask", "volumefusion", _FULL),
    )),
    Ablation("Merged ablation (supplement)", ("abs_rel", "rmse", "l1", "fscore"), (
        AblationRow("Atlas-style single stage", "atlas", dict(abs_rel=.061, rmse=.248, l1=.162, fscore=.499), ("", "", "", "")),
        AblationRow("w/o depth", "volumefusion:no-depth", dict(abs_rel=.060, rmse=.245, l1=.160, fscore=.495), ("", "", "x", "")),
        AblationRow("w/o overlap mask", "volumefusion:no-mask", dict(abs_rel=.060, rmse=.238, l1=.162, fscore=.475), ("x", "", "x", "")),
        AblationRow("3D Conv", "volumefusion:conv3d", dict(abs_rel=.058, rmse=.231, l1=.166, fscore=.460), ("x", "x", "", "x")),
        AblationRow("VolumeFusion", "volumefusion", _FULL, ("x", "", "x", "x")),
    ), "The paper's own tables disagree on w/o depth: RMSE .236 / L1 .159 in the main text, .245 / .160 here."),
)
MARK_HEADERS = ("Depth fusion", "Conv", "PosedConv", "Overlap")
PAPER_DEPTH_KEYS = keys("2d", "paper")  # the paper's 2D columns (Table 1)


@dataclass(frozen=True)
class Claim:
    text: str
    better: str  # method (or "volumefusion@before" for stage-1 depth before fusion)
    worse: str
    metrics: tuple


CLAIMS = (
    Claim("fused depth (after fusion) is better than stage-1 depth (before fusion)",
          "volumefusion", "volumefusion@before", PAPER_DEPTH_KEYS),
    Claim("two stage is better than single stage (Atlas)", "volumefusion", "atlas", ("rmse", "l1")),
    Claim("PosedConv is better than Rot interp", "volumefusion", "volumefusion:rot-interp", ("abs_rel", "rmse", "l1", "fscore")),
    Claim("Rot interp is better than 3D Conv", "volumefusion:rot-interp", "volumefusion:conv3d", ("abs_rel", "rmse", "l1", "fscore")),
    Claim("the overlap mask helps", "volumefusion", "volumefusion:no-mask", ("abs_rel", "rmse", "l1", "fscore")),
    Claim("the depth embedding helps", "volumefusion", "volumefusion:no-depth", ("rmse", "l1")),
)


# --------------------------------------------------------------------------- numbers of a run
def method_scores(rows: list[dict]) -> pd.DataFrame:
    """Per-scene scores, one row per (method, scene), failed ones too (they hold the empty
    reconstruction's scores, reports.means): the paper's columns (HEADERS), the 2D ones
    picked as the leaderboard picks them (reports.leaderboard.column), plus
    'volumefusion@before' rows whose 2D columns are VolumeFusion's own stage-1 depth (its
    depth_* columns, "before fusion") and whose other columns are empty."""
    df = scene_frame(rows)
    if df.empty:
        return df
    keep = ["method", "scene", "label", "depth_from", "status"]
    scores = pd.DataFrame({**{c: df[c] for c in keep}, **{k: column(df, k) for k in HEADERS}})
    vf = df[df["method"] == "volumefusion"]
    own = [f"{DEPTH_PREFIX[OWN]}{k}" for k in PAPER_DEPTH_KEYS]
    if len(vf) and all(c in vf for c in own) and vf[own].notna().any().any():
        before = pd.DataFrame({"method": "volumefusion@before", "scene": vf["scene"], "status": vf["status"],
                               "label": "VolumeFusion stage-1 depth Z~ (before fusion)", "depth_from": OWN,
                               **{k: vf[c] for k, c in zip(PAPER_DEPTH_KEYS, own)},
                               **{k: np.nan for k in HEADERS if k not in PAPER_DEPTH_KEYS}})
        scores = pd.concat([scores, before], ignore_index=True)
    return scores.reset_index(drop=True)


def _means(scores: pd.DataFrame) -> dict[str, dict]:
    """method -> {metric key: reports.means.Mean, label, scenes (ok/total), depth_from, ranked}."""
    out = {}
    ranked = averaging.ranked(scores)
    for method, g in scores.groupby("method"):
        vals = {k: averaging.scene_mean(g[k]) for k in HEADERS}
        vals["label"] = str(g["label"].dropna().iloc[0]) if g["label"].notna().any() else method
        vals["scenes"] = f"{int((g['status'] == OK).sum())}/{len(g)}"
        vals["ranked"] = method in ranked
        sources = set(g["depth_from"].dropna())
        vals["depth_from"] = {OWN: "own depth", "mesh": "mesh"}.get(sources.pop(), "?") if len(sources) == 1 else "mixed"
        out[method] = vals
    return out


# --------------------------------------------------------------------------- rendering
def _f(v) -> str:
    """Three decimals, the leading zero dropped as the paper prints them (.049); a
    reports.means.Mean with the scenes it is over where that is not all of them."""
    if isinstance(v, averaging.Mean):
        return v.cell(_f)
    if v is None or not np.isfinite(v):
        return "-"
    text = f"{v:.3f}"
    return text[1:] if text.startswith("0.") else text


def _grey(text: str) -> str:
    # <i> survives renderers that drop the colour (GitHub): the paper's cells stay marked
    return f'<i style="color:grey">{text}</i>' if text else text


def _table(header: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines)


def _bold_best(cells: list[dict], key: str) -> list[str]:
    """The cells of column `key` for rows of _means (an empty dict: not run), the best bold
    among the ranked rows (reports.means)."""
    values = {i: c[key].value for i, c in enumerate(cells) if key in c}
    best = averaging.best(values, {i for i, c in enumerate(cells) if c.get("ranked")}, key in HIGHER_IS_BETTER)
    return [("-" if key not in c else f"**{_f(c[key])}**" if best is not None and c.get("ranked")
             and c[key].value == best else _f(c[key])) for c in cells]


def main_table(means: dict[str, dict]) -> str:
    keys = list(HEADERS)
    ours = [m for m in MAIN_METHODS if m in means] + [m for m in means if m not in PAPER_METHODS and "@" not in m]
    cols = {k: _bold_best([means[m] for m in ours], k) for k in keys}

    def tail(m):
        return [means[m]["depth_from"], str(means[m]["scenes"])]

    body = [[means[m]["label"]] + [cols[k][i] for k in keys] + tail(m) for i, m in enumerate(ours)]
    if ORACLE in means:
        body.append([f"{means[ORACLE]['label']} (oracle: GT depth fused)"] + [_f(means[ORACLE][k]) for k in keys] + tail(ORACLE))
    body += [[_grey(f"{name} (paper, ScanNet)")] + [_grey(_f(v[k])) for k in keys] + ["", ""] for name, v in PAPER_MAIN.items()]
    return _table(["method"] + [HEADERS[k] for k in keys] + ["2D from", "scenes"], body) + "\n\n" + averaging.RULE


def ablation_table(ab: Ablation, means: dict[str, dict]) -> str:
    keys = list(ab.columns)
    merged = any(r.marks for r in ab.rows)
    ours = [means.get(r.method, {}) for r in ab.rows]
    cols = {k: _bold_best(ours, k) for k in keys}
    header = (list(MARK_HEADERS) if merged else ["row"]) + ["ours: method"] + [HEADERS[k] for k in keys] + \
        [_grey(f"paper {HEADERS[k]}") for k in keys]
    body = []
    for i, r in enumerate(ab.rows):
        lead = [("x" if m else "") for m in r.marks] if merged else [r.label]
        ran = r.method in means
        body.append(lead + [f"`{r.method}`" + ("" if ran else " (not run)")] + [cols[k][i] if ran else "-" for k in keys]
                    + [_grey(_f(r.paper.get(k))) for k in keys])
    return _table(header, body) + "\n\n" + averaging.RULE + (f"\n\n{ab.note}" if ab.note else "")


def before_after_table(means: dict[str, dict]) -> str:
    rows = [("VolumeFusion stage 1, Z~ (before fusion)", "volumefusion@before"),
            ("VolumeFusion, mesh-rendered (after fusion)", "volumefusion")]
    keys = list(PAPER_DEPTH_KEYS)
    present = [m for _, m in rows if m in means]
    if len(present) < 2:
        return "Not available: needs `volumefusion` with its stage-1 depths in the rows."
    cols = {k: _bold_best([means[m] for _, m in rows], k) for k in keys}
    body = [[label] + [cols[k][i] for k in keys] for i, (label, _) in enumerate(rows)]
    return _table(["depth"] + [HEADERS[k] for k in keys], body) + "\n\n" + averaging.RULE + \
        "\n\nThe paper shows this comparison as a figure (Fig. 6), without numbers."


def claim_verdicts(scores: pd.DataFrame) -> list[dict]:
    """For each claim: per metric, the two means, whether the direction holds on the means,
    and on how many of the paired scenes it holds."""
    out = []
    for c in CLAIMS:
        a = scores[scores["method"] == c.better].set_index("scene")
        b = scores[scores["method"] == c.worse].set_index("scene")
        if a.empty or b.empty:
            out.append({"claim": c, "status": "not run", "metrics": []})
            continue
        common = a.index.intersection(b.index)
        per = []
        for k in c.metrics:
            x = a.loc[common, k].replace([np.inf, -np.inf], np.nan).astype(float)
            y = b.loc[common, k].replace([np.inf, -np.inf], np.nan).astype(float)
            ok = x.notna() & y.notna()
            if not ok.any():
                continue
            sign = 1.0 if k in HIGHER_IS_BETTER else -1.0
            holds_scene = (sign * (x[ok] - y[ok]) > 0)
            mx, my = float(x[ok].mean()), float(y[ok].mean())
            per.append({"metric": k, "better": mx, "worse": my, "holds": sign * (mx - my) > 0,
                        "scenes": int(holds_scene.sum()), "of": int(ok.sum())})
        n = sum(p["holds"] for p in per)
        status = "reproduced" if per and n == len(per) else ("not reproduced" if n == 0 else "partly reproduced")
        out.append({"claim": c, "status": status if per else "not run", "metrics": per})
    return out


def claims_markdown(verdicts: list[dict]) -> str:
    lines = []
    for v in verdicts:
        c = v["claim"]
        lines.append(f"- **{c.text}** (`{c.better}` vs `{c.worse}`): **{v['status']}**")
        for p in v["metrics"]:
            rel = ">" if p["better"] > p["worse"] else "<" if p["better"] < p["worse"] else "="
            lines.append(f"    - {HEADERS[p['metric']]}: {_f(p['better'])} {rel} {_f(p['worse'])} "
                         f"({'holds' if p['holds'] else 'does not hold'}; holds on {p['scenes']} of {p['of']} scenes)")
    return "\n".join(lines)


def paper_markdown(rows: list[dict], title: str) -> tuple[str, list[dict]]:
    """(paper.md text, claim verdicts) of the stored rows of one dataset/protocol/convention."""
    scores = method_scores(rows)
    if scores.empty:
        return f"# {title}\n\nNo successful rows.\n", []
    means = _means(scores)
    verdicts = claim_verdicts(scores)
    grey = _grey(PAPER_SOURCE)
    parts = [
        f"# {title}\n",
        f"Our figures are means over this run's scenes; the figures in grey italics are the paper's ({grey}), "
        "for reference only: another dataset, a larger network trained far longer. Compare directions, not values. "
        "Best of ours per column in bold, by the rule under each table (the leaderboard's).\n",
        "## Main comparison (the paper's Table 1 layout)\n", main_table(means), "",
        "`2D from`: the 2D columns score the method's own depth maps (`own depth`) or depth rendered from its mesh at "
        "the GT cameras (`mesh`), as in the leaderboard. L1 is over observed GT voxels; Acc, Comp and F-score at 5 cm.\n",
    ]
    for ab in ABLATIONS:
        parts += [f"## {ab.title}\n", ablation_table(ab, means), ""]
    parts += ["## Depth before and after fusion\n", before_after_table(means), "",
              "## The paper's claims on this run\n", claims_markdown(verdicts), ""]
    return "\n".join(parts), verdicts
