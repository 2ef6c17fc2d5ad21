"""`reconbench info`: the scenes of a dataset root, with frame counts, sizes, intrinsics and
the camera path (length, median baseline, what the key-frame rule keeps): a check of a
capture before a long run."""
from __future__ import annotations

import json


def add_arguments(p) -> None:
    from bench.commands.reader_options import add_reader_options
    from bench.datasets import dataset_names

    p.add_argument("--dataset", required=True, choices=dataset_names(), help="dataset layout")
    p.add_argument("--root", default=None, help="dataset root (synthetic: optional, generated under --data-dir)")
    p.add_argument("--split", default=None, help="split name (train/val/test) or a text file of scene names")
    p.add_argument("--scenes", default=None, help="comma-separated scene names to select")
    p.add_argument("--stride", type=int, default=1, help="keep every STRIDE-th frame of each recording")
    p.add_argument("--max-frames", type=int, default=None, help="at most this many frames per scene")
    p.add_argument("--data-dir", default=None, help="synthetic benchmark cache (default $RECONBENCH_DATA or ~/.cache/reconbench)")
    p.add_argument("--json", action="store_true", help="print one JSON document instead of a table")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    add_reader_options(p)


def _k(K) -> str:
    return f"fx={K[0][0]:.2f} fy={K[1][1]:.2f} cx={K[0][2]:.2f} cy={K[1][2]:.2f}"


def format_table(rows: list[dict]) -> str:
    """One line per scene: frames (dropped), colour and depth sizes, K's, the camera path
    (length, median baseline) and the key frames the rule keeps."""
    head = ("scene", "frames", "dropped", "color HxW", "depth HxW", "K_color", "K_depth", "gt mesh", "path m",
            "median step", "key frames")
    body = [
        (r["scene_id"], str(r["frames"]), str(r["dropped"]), "x".join(map(str, r["color_hw"])),
         "x".join(map(str, r["depth_hw"])), _k(r["K_color"]), _k(r["K_depth"]), "yes" if r["gt_mesh"] else "no",
         f"{r['path_length_m']:.2f}", f"{100 * r['median_baseline_m']:.1f} cm, {r['median_rotation_deg']:.1f} deg",
         str(r["key_frames"]))
        for r in rows
    ]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(head, widths)).rstrip()]
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)).rstrip() for b in body]
    total = sum(r["frames"] for r in rows)
    keys = sum(r["key_frames"] for r in rows)
    rule = rows[0]["key_frame_rule"] if rows else ""
    lines += [f"  {r['scene_id']}: {note}" for r in rows if (note := _notes(r.get("meta", {})))]
    lines.append(f"{len(rows)} scenes, {total} frames; the key-frame rule ({rule}) keeps {keys}")
    return "\n".join(lines)


def _notes(meta: dict) -> str:
    """What a capture reader says about a scene: calibration, pairing, depth, reference."""
    out = []
    if "calibration" in meta:
        dist = meta.get("distortion") or []
        out.append(meta["calibration"] + (", undistorted" if any(dist) else ", no distortion"))
    elif meta.get("distortion") and any(meta["distortion"]):
        out.append("undistorted (k1 k2 p1 p2 k3 = " + " ".join(f"{v:g}" for v in meta["distortion"]) + ")")
    if "paired_frames" in meta:
        out.append(f"{meta['color_frames']} colour, {meta['depth_frames']} depth, {meta['paired_frames']} paired "
                   "within 0.02 s")
    if "color_depth_offset_ms" in meta:
        gap = meta["color_depth_offset_ms"]
        out.append(f"colour and depth stamped {gap['median']:g} ms apart (median; max {gap['max']:g}): depth posed at "
                   "its own time, reprojected to the colour camera")
    if meta.get("up_check"):
        out.append(meta["up_check"])
    if "depth" in meta:
        unit = f" ({meta['depth_unit_m']:g} m a unit)" if meta.get("depth_unit_m") else ""
        out.append(f"depth: {meta['depth']}{unit}")
    if meta.get("per_frame_intrinsics"):
        out.append("per-frame intrinsics")
    if "reference" in meta:
        out.append(f"3D reference: {meta['reference']}")
    return "; ".join(out)


def main(args) -> int:
    from bench.commands.reader_options import reader_options
    from bench.datasets import open_dataset

    scenes = [s for s in args.scenes.split(",") if s.strip()] if args.scenes else None
    extra = reader_options(args) if args.root is not None else {}
    ds = open_dataset(args.dataset, root=args.root, split=args.split, scenes=scenes, stride=args.stride,
                      data_dir=args.data_dir, max_frames=args.max_frames, up=args.up, **extra)
    rows = ds.describe()
    if args.json:
        print(json.dumps({"dataset": ds.name, "root": str(ds.root), "scenes": rows}, indent=2))
    else:
        print(f"{ds.name} at {ds.root}")
        print(format_table(rows))
    return 0
