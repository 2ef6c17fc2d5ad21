"""`reconbench` command line: one sub-command per module.

Each module in COMMANDS defines `add_arguments(parser)` and `main(args) -> int`, so a
sub-command lives beside the code it drives and the CLI stays a table.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "methods": ("bench.commands.methods", "list registered methods and whether each can run here"),
    "perf": ("bench.commands.perf", "speed and memory benchmarks"),
    "run": ("bench.commands.run", "run methods on a dataset's scenes and print the leaderboard"),
    "paper": ("bench.commands.paper", "the paper's main and ablation tables beside its ScanNet figures, one report"),
    "score": ("bench.commands.score", "score outside results (meshes, point clouds, depth maps) as ordinary rows"),
    "report": ("bench.commands.report", "rebuild leaderboards, plots and report.md from stored results"),
    "check-metrics": ("bench.commands.check_metrics", "run the analytic metric cases against a metric function"),
    "train": ("bench.commands.train", "train a learned method (VolumeFusion stage 1, ...); DDP under torchrun"),
    "info": ("bench.commands.info", "list a dataset's scenes: frame counts, image sizes, intrinsics"),
    "synth": ("bench.commands.synth", "write synthetic scenes (procedural rooms) in ScanNet's layout"),
    "prepare": ("bench.commands.prepare", "GT TSDFs at 4/8/16 cm by fusing GT depth, as Atlas prepares ScanNet"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="reconbench",
        description="Benchmark of 3D indoor reconstruction from posed RGB images (VolumeFusion, Atlas, COLMAP, ...)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod = importlib.import_module(module)
        mod.add_arguments(p)
        p.set_defaults(_module=mod)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args._module.main(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, KeyError, FileNotFoundError) as e:
        # errors that name the file and the problem: no traceback for the user
        if getattr(args, "debug", False):
            raise
        msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        print(f"reconbench {args.command}: error: {_one_line(msg)}", file=sys.stderr)
        return 2
    except OSError as e:
        # disk full, a read-only or vanished folder mid-run: what and where, in one line
        if getattr(args, "debug", False):
            raise
        where = f": {e.filename}" if e.filename else ""
        print(f"reconbench {args.command}: error: {_one_line(e.strerror or str(e))}{where} (--debug shows the traceback)",
              file=sys.stderr)
        return 2


def _one_line(msg: str) -> str:
    return " ".join(str(msg).split())


if __name__ == "__main__":
    raise SystemExit(main())
