"""Plots under OUT/plots/ from stored rows and artefacts (matplotlib, Agg backend).

Each function takes the scene DataFrame of `reports.leaderboard.scene_frame` (and the
results folder where it needs stored depth maps or meshes), writes one PNG atomically
and returns its path, or None when there is nothing to draw.
"""
from __future__ import annotations

import io
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from reports.io import atomic_write, read_depth_png  # noqa: E402

PREVIEWS = "previews"


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write(path, lambda f: f.write(buf.getvalue()))
    return path


def _ok(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["status"] == "ok"] if len(df) else df


def spread_plot(df: pd.DataFrame, plots: Path) -> Path | None:
    """F-score and AbsRel per method: a box over scenes with every scene as a dot."""
    ok = _ok(df)
    methods = sorted(ok["method"].unique()) if len(ok) else []
    if not methods:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(max(6, 1.6 * len(methods) + 3), 3.6))
    rng = np.random.default_rng(0)
    for ax, (key, title) in zip(axes, [("fscore", "F-score (higher is better)"), ("abs_rel", "AbsRel (lower is better)")]):
        data = [ok.loc[ok["method"] == m, key].replace([np.inf, -np.inf], np.nan).dropna().to_numpy() for m in methods]
        if any(len(d) for d in data):
            ax.boxplot([d if len(d) else [np.nan] for d in data], showfliers=False)
        for i, d in enumerate(data, start=1):
            ax.scatter(i + rng.uniform(-0.12, 0.12, len(d)), d, s=12, alpha=0.7, zorder=3)
        ax.set_xticks(range(1, len(methods) + 1), methods, rotation=30, ha="right")
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    return _save(fig, plots / "fscore_absrel.png")


def precision_recall_plot(df: pd.DataFrame, plots: Path) -> Path | None:
    """Precision against recall: one dot per scene, a large marker at each method's mean."""
    ok = _ok(df)
    ok = ok[ok["prec"].notna() & ok["recall"].notna()] if len(ok) else ok
    if not len(ok):
        return None
    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    for m, g in ok.groupby("method"):
        pts = ax.scatter(g["recall"], g["prec"], s=14, alpha=0.6)
        ax.scatter([g["recall"].mean()], [g["prec"].mean()], s=90, marker="*", color=pts.get_facecolor()[0],
                   edgecolor="k", label=m, zorder=3)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title("precision / recall per scene (star: mean)")
    return _save(fig, plots / "precision_recall.png")


def heatmap_plot(df: pd.DataFrame, plots: Path, key: str = "fscore") -> Path | None:
    """Scenes x methods heat map of one column (failed scenes blank)."""
    ok = _ok(df)
    if not len(ok) or ok[key].notna().sum() == 0:
        return None
    table = ok.pivot_table(index="scene", columns="method", values=key, aggfunc="mean")
    fig, ax = plt.subplots(figsize=(1.2 * table.shape[1] + 3, 0.35 * table.shape[0] + 1.8))
    im = ax.imshow(table.to_numpy(dtype=float), cmap="viridis", vmin=0, vmax=1 if key == "fscore" else None, aspect="auto")
    ax.set_xticks(range(table.shape[1]), table.columns, rotation=30, ha="right")
    ax.set_yticks(range(table.shape[0]), table.index)
    if table.size <= 400:
        for (i, j), v in np.ndenumerate(table.to_numpy(dtype=float)):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7, color="w" if v < 0.6 else "k")
    fig.colorbar(im, ax=ax, label=key)
    ax.set_title(f"{key} per scene")
    return _save(fig, plots / f"heatmap_{key}.png")


def preview_scenes(*outs: Path) -> list[tuple[str, str, Path]]:
    """(dataset, scene, folder) of every stored preview under OUT/previews/ (the first
    folder that has one wins)."""
    found = {}
    for out in outs:
        for cams in sorted((Path(out) / PREVIEWS).glob("*/*/cameras.json")):
            found.setdefault((cams.parent.parent.name, cams.parent.name), cams.parent)
    return [(d, s, f) for (d, s), f in found.items()]


def load_preview_cameras(folder: Path) -> list[dict]:
    try:
        return json.loads((folder / "cameras.json").read_text())["frames"]
    except (OSError, KeyError, json.JSONDecodeError) as e:
        raise ValueError(f"{folder / 'cameras.json'}: unreadable preview cameras ({e})") from e


def depth_error_plot(df: pd.DataFrame, out: Path, plots: Path, dataset: str, scene: str, folder: Path,
                     max_error_m: float = 0.3) -> Path | None:
    """For the preview frames of one scene: GT depth, then per method its scored depth and
    its absolute error (metres; black where either is invalid)."""
    rows = df[(df["dataset"] == dataset) & (df["scene"] == scene) & (df["status"] == "ok")]
    cams = load_preview_cameras(folder)
    methods = [(r["method"], Path(r["result_dir"])) for _, r in rows.iterrows() if "result_dir" in r]
    if not cams or not methods:
        return None
    ncol = 1 + 2 * len(methods)
    fig, axes = plt.subplots(len(cams), ncol, figsize=(2.2 * ncol, 1.8 * len(cams) + 0.4), squeeze=False)
    for i, cam in enumerate(cams):
        gt = read_depth_png(folder / "gt_depth" / f"{cam['frame_id']}.png")
        vmax = float(np.percentile(gt[gt > 0], 99)) if (gt > 0).any() else 1.0
        axes[i, 0].imshow(np.ma.masked_equal(gt, 0), cmap="turbo", vmin=0, vmax=vmax)
        axes[i, 0].set_title(f"GT {cam['frame_id']}", fontsize=8)
        for j, (m, rdir) in enumerate(methods):
            p = rdir / "depth" / f"{cam['frame_id']}.png"
            ax_d, ax_e = axes[i, 1 + 2 * j], axes[i, 2 + 2 * j]
            if p.exists():
                pred = read_depth_png(p)
                ax_d.imshow(np.ma.masked_equal(pred, 0), cmap="turbo", vmin=0, vmax=vmax)
                err = np.where((pred > 0) & (gt > 0), np.abs(pred - gt), np.nan)
                ax_e.imshow(err, cmap="magma", vmin=0, vmax=max_error_m)
            else:
                ax_d.text(0.5, 0.5, "no depth", ha="center", va="center", transform=ax_d.transAxes)
            ax_d.set_title(m, fontsize=8)
            ax_e.set_title(f"|error| {m}", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_facecolor("k")
    fig.suptitle(f"{dataset}/{scene}: depth and absolute error (0 - {max_error_m} m)", fontsize=9)
    return _save(fig, plots / f"depth_errors_{scene}.png")


def mesh_plot(df: pd.DataFrame, plots: Path, dataset: str, scene: str, folder: Path,
              renderer: str = "raycast") -> tuple[Path | None, str]:
    """Each method's mesh of one scene rendered beside the GT mesh from a preview camera.
    Returns (path, which renderer drew it)."""
    from reports.render import render_meshes

    rows = df[(df["dataset"] == dataset) & (df["scene"] == scene) & (df["status"] == "ok")]
    meshes = []
    if (folder / "gt_mesh.ply").exists():
        meshes.append(("GT", folder / "gt_mesh.ply"))
    for _, r in rows.iterrows():
        p = Path(r["result_dir"]) / "mesh.ply"
        if p.exists():
            meshes.append((r["method"], p))
    cams = load_preview_cameras(folder)
    if not meshes or not cams:
        return None, ""
    images, used = render_meshes([p for _, p in meshes], cams[0], renderer)
    fig, axes = plt.subplots(1, len(meshes), figsize=(3.2 * len(meshes), 2.8), squeeze=False)
    for ax, (name, _), img in zip(axes[0], meshes, images):
        ax.imshow(img)
        ax.set_title(name, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{dataset}/{scene} meshes", fontsize=9)
    return _save(fig, plots / f"meshes_{scene}.png"), used


def make_plots(df: pd.DataFrame, out: Path, renderer: str = "raycast", more: list[Path] = ()) -> dict:
    """Every plot; returns {'figures': [(title, path)], 'notes': [str]}."""
    out = Path(out)
    plots = out / "plots"
    figures, notes = [], []
    if df.empty:
        return {"figures": figures, "notes": ["no rows: no plots"]}
    for title, fn in [("F-score and AbsRel per method", spread_plot), ("Precision and recall", precision_recall_plot),
                      ("F-score per scene", heatmap_plot)]:
        p = fn(df, plots)
        if p is not None:
            figures.append((title, p))
    for dataset, scene, folder in preview_scenes(out, *more):
        if not ((df["dataset"] == dataset) & (df["scene"] == scene)).any():
            continue
        p = depth_error_plot(df, out, plots, dataset, scene, folder)
        if p is not None:
            figures.append((f"Depth and error maps, {scene}", p))
        p, used = mesh_plot(df, plots, dataset, scene, folder, renderer)
        if p is not None:
            figures.append((f"Meshes, {scene}", p))
            notes.append(f"mesh pictures of {scene}: {used}")
    return {"figures": figures, "notes": notes}
