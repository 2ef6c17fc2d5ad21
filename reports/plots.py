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

from reports import means  # noqa: E402
from reports.leaderboard import column  # noqa: E402
from store.files import atomic_write, read_depth_png, write_text  # noqa: E402
from store.row import OK  # noqa: E402
from store.layout import (  # noqa: E402
    GT_MESH_FILE, MESH_FILE, METRICS_FILE, PLOTS, depth_png, gt_depth_png, preview_folders, read_preview_cameras,
)



def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write(path, lambda f: f.write(buf.getvalue()))
    return path


def _ok(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["status"] == OK] if len(df) else df


def spread_plot(df: pd.DataFrame, plots: Path) -> Path | None:
    """F-score and AbsRel per method: a box over scenes with every scene as a dot."""
    ok = _ok(df)
    methods = sorted(ok["method"].unique()) if len(ok) else []
    if not methods:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(max(6, 1.6 * len(methods) + 3), 3.6))
    rng = np.random.default_rng(0)
    for ax, (key, title) in zip(axes, [("fscore", "F-score (higher is better)"), ("abs_rel", "AbsRel (lower is better)")]):
        vals = column(ok, key)  # AbsRel of the depth each row's depth_from names, as the leaderboard
        data = [vals[ok["method"] == m].replace([np.inf, -np.inf], np.nan).dropna().to_numpy() for m in methods]
        if any(len(d) for d in data):
            ax.boxplot([d if len(d) else [np.nan] for d in data], showfliers=False)
        for i, d in enumerate(data, start=1):
            ax.scatter(i + rng.uniform(-0.12, 0.12, len(d)), d, s=12, alpha=0.7, zorder=3)
        ax.set_xticks(range(1, len(methods) + 1), methods, rotation=30, ha="right")
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    return _save(fig, plots / "fscore_absrel.png")


def precision_recall_plot(df: pd.DataFrame, plots: Path) -> Path | None:
    """Precision against recall: one dot per ok scene, a large marker at each method's mean
    (the leaderboard's: reports.means, a failed scene counted as empty)."""
    ok = _ok(df)
    ok = ok[ok["prec"].notna() & ok["recall"].notna()] if len(ok) else ok
    if not len(ok):
        return None
    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    for m, g in ok.groupby("method"):
        pts = ax.scatter(g["recall"], g["prec"], s=14, alpha=0.6)
        every = df[df["method"] == m]
        ax.scatter([means.scene_mean(every["recall"]).value], [means.scene_mean(every["prec"]).value], s=90,
                   marker="*", color=pts.get_facecolor()[0], edgecolor="k", label=m, zorder=3)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    _legend_outside(ax)
    ax.set_title("precision / recall per scene (star: mean)")
    return _save(fig, plots / "precision_recall.png")


def _legend_outside(ax) -> None:
    """The legend right of the axes, never over the data."""
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, frameon=False)


def threshold_plot(df: pd.DataFrame, plots: Path) -> Path | None:
    """F-score against the distance threshold, one line per method (mean over scenes,
    every row counted as the leaderboard counts it), as Tanks and Temples and ETH3D publish."""
    from metrics.table import threshold_of
    from reports.leaderboard import curve_columns

    cols = curve_columns(df, "fscore") if len(df) else []
    if len(cols) < 2:
        return None
    cm = [threshold_of(c)[1] * 100 for c in cols]
    fig, ax = plt.subplots(figsize=(5.6, 3.8))
    for m, g in df.groupby("label" if "label" in df else "method"):
        ax.plot(cm, [means.scene_mean(g[c]).value for c in cols], marker="o", label=m)
    ax.set_xscale("log")
    ax.set_xticks(cm, [f"{c:g}" for c in cm])
    ax.set_xlabel("distance threshold (cm)")
    ax.set_ylabel("F-score")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    _legend_outside(ax)
    ax.set_title("F-score against the threshold (mean over scenes)")
    return _save(fig, plots / "fscore_threshold.png")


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
        for folder in preview_folders(out):
            found.setdefault((folder.parent.name, folder.name), folder)
    return [(d, s, f) for (d, s), f in found.items()]


DEPTH_CMAP = "viridis"  # depth in metres; the error maps use the meshes' ERROR_CMAP
MAX_DEPTH_ERROR_M = 0.3  # top of the depth-error colour bar (metres)
INVALID_COLOR = "0.85"  # where a depth map has no value


def depth_error_plot(df: pd.DataFrame, out: Path, plots: Path, dataset: str, scene: str, folder: Path,
                     max_error_m: float = MAX_DEPTH_ERROR_M) -> Path | None:
    """The preview frames of one scene, the same for every method: a row of GT depth, then
    one row per method with its scored depth and its absolute error beside each frame;
    colour bars in metres (grey where a map has no value)."""
    from reports.pictures import ERROR_CMAP

    rows = df[(df["dataset"] == dataset) & (df["scene"] == scene) & (df["status"] == OK)]
    cams = read_preview_cameras(folder)
    abs_rel = column(rows, "abs_rel") if len(rows) else pd.Series(dtype=float)
    methods = [(r["method"], Path(r["result_dir"]), abs_rel[i]) for i, r in rows.iterrows() if "result_dir" in r]
    if not cams or not methods:
        return None
    gts = [read_depth_png(gt_depth_png(folder, c["frame_id"])) for c in cams]
    valid = np.concatenate([g[g > 0] for g in gts])
    vmax = float(np.percentile(valid, 99)) if len(valid) else 1.0
    h, w = gts[0].shape
    pw = 2.4
    ph = pw * h / w + 0.3
    nrow, ncol = 1 + len(methods), 2 * len(cams)
    fig, axes = plt.subplots(nrow, ncol, figsize=(pw * ncol + 1.6, ph * nrow + 0.6), squeeze=False)
    depth_cmap = plt.get_cmap(DEPTH_CMAP).with_extremes(bad=INVALID_COLOR)
    err_cmap = plt.get_cmap(ERROR_CMAP).with_extremes(bad=INVALID_COLOR)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    for j, (cam, gt) in enumerate(zip(cams, gts)):
        axes[0, 2 * j].imshow(np.ma.masked_equal(gt, 0), cmap=depth_cmap, vmin=0, vmax=vmax)
        axes[0, 2 * j].set_title(f"GT depth, frame {cam['frame_id']}", fontsize=9)
        axes[0, 2 * j + 1].axis("off")
        for i, (m, rdir, abs_rel) in enumerate(methods, start=1):
            ax_d, ax_e = axes[i, 2 * j], axes[i, 2 * j + 1]
            p = depth_png(rdir, cam["frame_id"])
            if p.exists():
                pred = read_depth_png(p)
                ax_d.imshow(np.ma.masked_equal(pred, 0), cmap=depth_cmap, vmin=0, vmax=vmax)
                err = np.ma.masked_invalid(np.where((pred > 0) & (gt > 0), np.abs(pred - gt), np.nan))
                ax_e.imshow(err, cmap=err_cmap, vmin=0, vmax=max_error_m)
            else:
                for ax in (ax_d, ax_e):
                    ax.text(0.5, 0.5, "no depth", ha="center", va="center", transform=ax.transAxes)
            score = f" (AbsRel {abs_rel:.3f})" if abs_rel is not None and np.isfinite(abs_rel) else ""
            ax_d.set_title(f"{m}{score}", fontsize=9)
            ax_e.set_title(f"{m}: |error|", fontsize=9)
    fig.subplots_adjust(left=0.01, right=1 - 1.6 / (pw * ncol + 1.6), bottom=0.01,
                        top=1 - 0.6 / (ph * nrow + 0.6), wspace=0.04, hspace=0.3 / ph)
    x0 = 1 - 1.35 / (pw * ncol + 1.6)
    bw = 0.15 / (pw * ncol + 1.6)
    cb = fig.colorbar(plt.cm.ScalarMappable(cmap=depth_cmap, norm=plt.Normalize(0, vmax)),
                      cax=fig.add_axes([x0, 0.55, bw, 0.35]))
    cb.set_label("depth (m)", fontsize=9)
    cb = fig.colorbar(plt.cm.ScalarMappable(cmap=err_cmap, norm=plt.Normalize(0, max_error_m)),
                      cax=fig.add_axes([x0, 0.08, bw, 0.35]), extend="max")
    cb.set_label("|depth error| (m)", fontsize=9)
    fig.suptitle(f"{dataset}/{scene}: depth the 2D columns scored, and its absolute error (grey: no value)",
                 fontsize=10, x=0.01, ha="left")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    path = plots / scene / "depth.png"
    atomic_write(path, lambda f: f.write(buf.getvalue()))
    return path


def mesh_pictures(df: pd.DataFrame, plots: Path, dataset: str, scene: str, folder: Path,
                  renderer: str = "raycast") -> dict | None:
    """Error-coloured PLYs and the top and camera figures of one scene
    (reports.pictures.scene_pictures), or None without a GT mesh or a preview camera."""
    from reports.pictures import scene_pictures

    rows = df[(df["dataset"] == dataset) & (df["scene"] == scene) & (df["status"] == OK)]
    cams = read_preview_cameras(folder)
    if not (folder / GT_MESH_FILE).exists() or not cams or rows.empty:
        return None
    return scene_pictures([r.to_dict() for _, r in rows.iterrows()], folder / GT_MESH_FILE, folder, plots,
                          dataset, scene, cams, renderer)


def mesh_view(df: pd.DataFrame, plots: Path, dataset: str, scene: str, folder: Path) -> Path | None:
    """plots/<scene>/view.js, the scene's interactive 3D view (reports.viewer.scene_view), or
    None without a GT mesh, a preview camera or a surface."""
    from reports.render import up_axis
    from reports.viewer import scene_view

    rows = df[(df["dataset"] == dataset) & (df["scene"] == scene) & (df["status"] == "ok")]
    cams = read_preview_cameras(folder)
    if not (folder / GT_MESH_FILE).exists() or not cams or rows.empty:
        return None
    view = scene_view([r.to_dict() for _, r in rows.iterrows()], folder / GT_MESH_FILE, plots, dataset, scene, cams,
                      up_axis(cams))
    return view["view"] if view else None


def make_plots(df: pd.DataFrame, out: Path, renderer: str = "raycast", more: list[Path] = (),
               pictures: bool = True) -> dict:
    """Every plot; returns {'figures': [(title, path)], 'notes': [str], 'scenes': {scene:
    {'meshes': {method: {kind: path}}, 'seconds': float}}}. pictures=False: the charts only,
    no depth or mesh pictures."""
    import time

    out = Path(out)
    plots = out / PLOTS
    figures, notes, scenes = [], [], {}
    if df.empty:
        return {"figures": figures, "notes": ["no rows: no plots"], "scenes": scenes}
    for title, fn in [("F-score and AbsRel per method", spread_plot), ("Precision and recall", precision_recall_plot),
                      ("F-score against the distance threshold", threshold_plot), ("F-score per scene", heatmap_plot)]:
        p = fn(df, plots)
        if p is not None:
            figures.append((title, p))
    if not pictures:
        notes.append("pictures turned off (--no-pictures): no depth or mesh pictures")
        return {"figures": figures, "notes": notes, "scenes": scenes}
    renderers, kept = {}, []
    for dataset, scene, folder in preview_scenes(out, *more):
        sel = (df["dataset"] == dataset) & (df["scene"] == scene)
        if not sel.any():
            continue
        key = _pictures_key(df[sel], folder, renderer)
        cached = _cached_pictures(plots / scene, key, df[sel])
        if cached is not None:
            figures += cached["figures"]
            scenes[scene] = {"meshes": cached["meshes"], "view": cached["view"], "seconds": 0.0, "cpu_seconds": 0.0,
                             "cached": True}
            kept.append(scene)
            continue
        t0, c0 = time.perf_counter(), time.process_time()
        scene_figures = []
        p = depth_error_plot(df, out, plots, dataset, scene, folder)
        if p is not None:
            scene_figures.append((f"Depth and error maps, {scene}", p))
        pics = mesh_pictures(df, plots, dataset, scene, folder, renderer)
        if pics is not None:
            scene_figures += pics["figures"]
            renderers.setdefault(pics["renderer"], []).append(scene)
        figures += scene_figures
        meshes = pics["meshes"] if pics else {}
        view = mesh_view(df, plots, dataset, scene, folder)
        scenes[scene] = {"meshes": meshes, "view": view, "seconds": time.perf_counter() - t0,
                         "cpu_seconds": time.process_time() - c0}
        _stamp_pictures(plots / scene, key, scene_figures, meshes, pics["renderer"] if pics else "", view)
    for used, names in renderers.items():
        if used:
            notes.append(f"mesh pictures of {', '.join(names)}: {used}")
    drawn = [v for v in scenes.values() if not v.get("cached")]
    if drawn:
        secs = [v["seconds"] for v in drawn]
        cpu = [v["cpu_seconds"] for v in drawn]
        notes.append(f"pictures took {sum(secs):.1f} s for {len(secs)} scene{'s' * (len(secs) > 1)} "
                     f"({np.mean(secs):.1f} s per scene, {np.mean(cpu):.1f} s of CPU time)")
    if kept:
        notes.append(f"pictures of {len(kept)} scene{'s' * (len(kept) > 1)} kept: their rows and previews have not "
                     f"changed since they were drawn ({', '.join(kept)})")
    return {"figures": figures, "notes": notes, "scenes": scenes}


# ------------------------------------------------------------------ pictures drawn once
STAMP = "pictures.json"  # beside a scene's pictures: what they were drawn from


def _pictures_key(rows: pd.DataFrame, folder: Path, renderer: str) -> str:
    """What a scene's pictures depend on: the renderer, each row's metrics.json (written
    last, so it changes with the mesh and depth maps) and the preview's files."""
    def stat(p: Path):
        try:
            st = p.stat()
            return [st.st_size, st.st_mtime_ns]
        except OSError:
            return None

    from reports.viewer import VIEW_FORMAT

    key = {"renderer": renderer, "view": VIEW_FORMAT,
           "rows": sorted([str(r["method"]), stat(Path(r["result_dir"]) / METRICS_FILE)] for _, r in rows.iterrows()),
           "preview": [[p.relative_to(folder).as_posix(), stat(p)] for p in sorted(folder.rglob("*")) if p.is_file()]}
    return json.dumps(key, sort_keys=True)


def _stamp_pictures(scene_plots: Path, key: str, figures: list, meshes: dict, renderer: str,
                    view: Path | None = None) -> None:
    write_text(scene_plots / STAMP, json.dumps({
        "key": key, "renderer": renderer, "figures": [[t, Path(p).name] for t, p in figures],
        "view": Path(view).name if view else None,
        "meshes": {m: {k: Path(v).name for k, v in d.items() if k != "mesh"} for m, d in meshes.items()}}))


def _cached_pictures(scene_plots: Path, key: str, rows: pd.DataFrame) -> dict | None:
    """The figures and coloured meshes of a scene drawn from the same `key`, or None."""
    try:
        stamp = json.loads((scene_plots / STAMP).read_text())
    except (OSError, ValueError):
        return None
    if stamp.get("key") != key:
        return None
    figures = [(t, scene_plots / name) for t, name in stamp["figures"]]
    dirs = {str(r["method"]): Path(r["result_dir"]) for _, r in rows.iterrows()}
    meshes = {m: {"mesh": dirs[m] / MESH_FILE, **{k: scene_plots / n for k, n in d.items()}}
              for m, d in stamp["meshes"].items() if m in dirs}
    view = scene_plots / stamp["view"] if stamp.get("view") else None
    files = [p for _, p in figures] + [p for d in meshes.values() for p in d.values()] + ([view] if view else [])
    return {"figures": figures, "meshes": meshes, "view": view} if all(p.exists() for p in files) else None
