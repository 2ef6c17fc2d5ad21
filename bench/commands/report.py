"""`reconbench report OUT [MORE ...]`: rebuild leaderboards, plots and report.md from the
stored rows (OUT/<method>/<scene>/metrics.json), never recomputing a metric. Shards of one
run that wrote to several folders are merged into the first."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("out", help="results folder")
    p.add_argument("more", nargs="*", help="further results folders (other shards) to merge into OUT")
    p.add_argument("--renderer", default="raycast", choices=["raycast", "open3d"], help="mesh pictures")
    p.add_argument("--no-pictures", action="store_true", help="no mesh or depth pictures (tables and charts only)")
    p.add_argument("--debug", action="store_true", help="tracebacks instead of one-line errors")


def main(args) -> int:
    from reports.page import write_report

    report = write_report(args.out, *args.more, renderer=args.renderer, pictures=not args.no_pictures)
    print(report["leaderboard_md"])
    return 0
