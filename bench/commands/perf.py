"""`reconbench perf TARGET`: speed and memory benchmarks (never asserted by tests).

Each target is a module in bench/perf/ with `add_arguments(parser)` and `main(args)`.
"""
from __future__ import annotations

import importlib

# target -> module
TARGETS: dict[str, str] = {
    "metrics": "bench.perf.metrics",
    "posedconv": "bench.perf.posedconv",
    "inference": "bench.perf.inference",
    "synthetic": "bench.perf.synthetic",
    "harness": "bench.perf.harness",
    "planesweep": "bench.perf.planesweep",
    "frames": "bench.perf.frames",
    "stages": "bench.perf.stages",
    "memory": "bench.perf.memory",
    "train": "bench.training.perf",
    "parallax": "bench.perf.parallax",
    "depth-use": "bench.perf.depth_use",
    "matching": "bench.perf.matching",
}


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="target", metavar="TARGET")
    for name, module in TARGETS.items():
        mod = importlib.import_module(module)
        summary = (mod.__doc__ or "").strip().splitlines()[0]
        q = sub.add_parser(name, help=summary.replace("%", "%%"))  # argparse formats help with %
        mod.add_arguments(q)
        q.set_defaults(_perf=mod)


def main(args) -> int:
    if getattr(args, "target", None) is None:
        print("targets:", ", ".join(TARGETS) or "none")
        return 0
    return int(args._perf.main(args) or 0)
