"""`reconbench synth`: write synthetic scenes in ScanNet's exported layout."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("--out", required=True, help="dataset root to write (scans/, splits/, VERSION)")
    p.add_argument("--scenes", type=int, default=None, help="number of scenes (default: the config's count for the split)")
    p.add_argument("--frames", type=int, default=None, help="key frames per scene (default: the config's)")
    p.add_argument("--seed", type=int, default=None, help="base seed; scene seeds never repeat across splits")
    p.add_argument("--split", default="test", choices=("train", "val", "test"), help="split to write")
    p.add_argument("--config", default=None, help="YAML config (a path, or a shipped config's name: synthetic/scannet-sizes.yaml; default: SyntheticConfig's defaults)")
    p.add_argument("--quick", action="store_true", help="start from the shipped synthetic/quick.yaml (small, fast)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides, e.g. color_hw=[240,320]")
    p.add_argument("--workers", type=int, default=None, help="processes rendering scenes (default: cores, at most 4)")
    p.add_argument("--debug", action="store_true", help="show tracebacks")


def main(args) -> int:
    import time

    from bench.synthetic.config import load_synthetic_config
    from bench.synthetic.writer import default_workers, generate_split

    overrides = list(args.set)
    if args.scenes is not None:
        overrides.append(f"{args.split}_scenes={args.scenes}")
    if args.frames is not None:
        overrides.append(f"frames={args.frames}")
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    cfg = load_synthetic_config(quick=args.quick, path=args.config, overrides=overrides)
    start = time.perf_counter()
    workers = default_workers() if args.workers is None else args.workers
    root = generate_split(args.out, args.split, cfg, progress=True, workers=workers)
    n = cfg.scenes(args.split)
    print(f"{root}: {n} {args.split} scenes x {cfg.frames} frames ({time.perf_counter() - start:.1f} s); "
          f"scene list {root / 'splits' / (args.split + '.txt')}")
    return 0
