"""`reconbench prepare`: GT TSDFs (4, 8, 16 cm) of every scene of a dataset, as Atlas prepares ScanNet."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("--dataset", default="synthetic", help="dataset layout (scannet, 7scenes, synthetic, ...)")
    p.add_argument("--root", default=None, help="dataset root (synthetic: optional, generated under --data-dir)")
    p.add_argument("--split", default=None, help="split name (train/val/test) or a text file of scene names")
    p.add_argument("--scenes", default=None, help="comma-separated scene names to select")
    p.add_argument("--data-dir", default=None, help="synthetic benchmark cache (default $RECONBENCH_DATA or ~/.cache/reconbench)")
    p.add_argument("--quick", action="store_true", help="synthetic: the quick benchmark")
    p.add_argument("--synthetic-config", default=None, metavar="PATH",
                   help="synthetic: the benchmark of this config (synthetic/wide.yaml: <data-dir>/synthetic-wide)")
    p.add_argument("--out", default="results", help="results folder; the GT cache is OUT/gt/<dataset>/<scene>/")
    p.add_argument("--cache-dir", default=None, help="GT cache folder (default OUT/gt/<dataset>)")
    p.add_argument("--device", default="cpu", help="fusion device (cpu, cuda, cuda:1)")
    p.add_argument("--debug", action="store_true", help="show tracebacks")


def main(args) -> int:
    import time
    from pathlib import Path

    from tqdm import tqdm

    from bench.datasets import open_dataset
    from bench.gt import GTConfig, prepare_scene
    from store.layout import gt_cache_dir

    kwargs = {}
    if args.dataset == "synthetic" and args.root is None:
        kwargs = {"quick": args.quick, "config": args.synthetic_config}
    scenes = [s for s in args.scenes.split(",") if s] if args.scenes else None
    dataset = open_dataset(args.dataset, root=args.root, split=args.split, scenes=scenes, data_dir=args.data_dir, **kwargs)
    cache_dir = Path(args.cache_dir) if args.cache_dir else gt_cache_dir(args.out, args.dataset)
    cfg = GTConfig()
    times = []
    bar = tqdm(dataset, total=len(dataset), desc="GT preparation", unit="scene")
    for scene in bar:
        bar.set_postfix_str(scene.name)
        start = time.perf_counter()
        prepare_scene(scene, cache_dir, cfg, progress=False, device=args.device)
        times.append(time.perf_counter() - start)
    mean = sum(times) / max(len(times), 1)
    print(f"{cache_dir}: GT TSDFs of {len(times)} scenes at {', '.join(str(v) for v in cfg.voxel_sizes)} m "
          f"({mean:.2f} s per scene, cached scenes included)")
    return 0
