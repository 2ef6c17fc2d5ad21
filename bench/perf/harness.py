"""harness: time of `reconbench run --quick` (fresh results folder) and where it goes.

Runs the quick synthetic benchmark into a temporary results folder (the data are
generated on first use under --data-dir, which is kept) with the given methods, then
prints the wall time of the whole run, the methods' seconds per scene from the stored
rows, and what is left for data, evaluation and reports.
"""
from __future__ import annotations

import tempfile
import time


def add_arguments(p) -> None:
    p.add_argument("--methods", default=None, help="comma-separated methods (default: every one that runs here)")
    p.add_argument("--data-dir", default=None, help="where the quick synthetic benchmark lives")
    p.add_argument("--device", default="cpu")


def main(args) -> int:
    import pandas as pd

    from bench.cli import main as cli

    with tempfile.TemporaryDirectory() as out:
        argv = ["run", "--quick", "--out", out, "--no-progress", "--device", args.device]
        if args.methods:
            argv += ["--methods", args.methods]
        if args.data_dir:
            argv += ["--data-dir", args.data_dir]
        t0 = time.perf_counter()
        code = cli(argv)
        wall = time.perf_counter() - t0
        rows = pd.read_csv(f"{out}/scenes.csv")
    methods_s = float(rows["seconds"].fillna(0).sum())
    print(f"reconbench run --quick: {wall:.1f} s wall (exit code {code})")
    for m, g in rows.groupby("method"):
        print(f"  {m:<24} {g['seconds'].mean():7.1f} s/scene reconstruct, peak {g['peak_mb'].max():6.0f} MB")
    print(f"  data + evaluation + reports: {wall - methods_s:.1f} s")
    return 0
