"""`reconbench paper`: the paper's comparison and ablation tables in one report.

Runs the main methods (COLMAP, plane sweep, VolumeFusion stage 1 + TSDF fusion, Atlas,
VolumeFusion), the four ablation variants and the GT-depth oracle on a dataset's scenes
(default: the built-in synthetic test split), exactly as `reconbench run` does (same
options, same cached results), then writes OUT/paper.md and OUT/paper.html: Table 1, the
PosedConv, depth-fusion, overlap-mask and merged ablations, depth before vs after fusion,
each beside the paper's ScanNet figures (grey, labelled), and a verdict on each of the
paper's claims for this run.

    reconbench paper                                   # synthetic test split
    reconbench paper --dataset scannet --root /data/scannet --device cuda
"""
from __future__ import annotations

import sys

from bench.commands import run

DEFAULT_OUT = "results-paper"


def add_arguments(p) -> None:
    run.add_arguments(p)
    p.set_defaults(out=DEFAULT_OUT)
    for action in p._actions:
        if action.dest == "methods":
            action.help = "comma-separated subset of the paper's methods (default: all of them)"
        if action.dest == "out":
            action.help = f"results folder (default: {DEFAULT_OUT})"


def main(args) -> int:
    from reports.html import markdown_page
    from store.files import write_text
    from reports.page import pictures_markdown
    from reports.paper import PAPER_METHODS, paper_markdown

    names = [n.strip() for n in args.methods.split(",") if n.strip()] if args.methods else list(PAPER_METHODS)
    code, out, report = run.run_methods(args, names)
    rows = [r for r in report["rows"] if r.get("dataset") == report["dataset"] and r.get("protocol") == args.protocol
            and r.get("convention") == args.convention and r.get("method") in names]
    title = f"VolumeFusion's tables on {report['dataset']} (protocol {args.protocol}, convention {args.convention})"
    md, verdicts = paper_markdown(rows, title)
    md += "\n" + pictures_markdown(report["figures"], report["scenes"], out)
    write_text(out / "paper.md", md)
    write_text(out / "paper.html", markdown_page(md, title))
    print(md)
    print(f"paper tables in {out}/paper.md and {out}/paper.html", file=sys.stderr)
    return code
