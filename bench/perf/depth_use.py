"""Does stage 2 use its depth? VolumeFusion's F-score with stage 1's depth, the GT depth and zeros embedded.

    reconbench perf depth-use --split val --scenes 2
    reconbench perf depth-use --method volumefusion:no-mask --checkpoint ckpt/vf/best.pt

A stage 2 that learned from its depth channel scores higher with GT depth than with
zeros; one that learned a visual hull from features alone scores the same. Runs on the
validation split by default: a diagnostic, never a tuning signal on the test split.
"""
from __future__ import annotations

EMBEDS = ("stage1", "gt", "zeros")


def add_arguments(p) -> None:
    p.add_argument("--method", default="volumefusion", help="volumefusion or one of its variants")
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--dataset", default="synthetic")
    p.add_argument("--root", default=None)
    p.add_argument("--split", default="val")
    p.add_argument("--scenes", type=int, default=2)
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", default="auto")


def main(args) -> int:
    import tempfile

    import numpy as np

    from bench.datasets import open_dataset
    from bench.evaluate import EvalConfig, evaluate
    from bench.gt import attach_gt
    from methods.base import load_method

    kwargs = {"split": args.split, "max_frames": args.max_frames}
    if args.root:
        kwargs["root"] = args.root
    ds = open_dataset(args.dataset, **kwargs)
    method = load_method(args.method, device=args.device, checkpoint=args.checkpoint, precision=args.precision)
    scores: dict[str, list[float]] = {e: [] for e in EMBEDS}
    with tempfile.TemporaryDirectory() as gt_dir:
        for name in list(ds.scene_names)[: args.scenes or None]:
            scene = attach_gt(ds.load_scene(name), gt_dir, device=args.device)
            row = []
            for embed in EMBEDS:
                ev = evaluate(method.reconstruct(scene, embed=embed), scene, EvalConfig(), device=args.device)
                f = float(ev.metrics.get("fscore", np.nan))
                scores[embed].append(f)
                row.append(f"{embed} {f:.3f}")
            print(f"{name}: F " + ", ".join(row))
    means = ", ".join(f"{e} {np.nanmean(v):.3f}" for e, v in scores.items())
    print(f"{method.display_name} ({method.checkpoint}), {args.dataset} {args.split}: mean F with {means}")
    return 0
