"""`reconbench score`: outside results (a folder of meshes, point clouds, depth maps) scored
under the same protocol as the built-in methods, as ordinary rows marked external.

Nothing runs: bench.external reads each scene's files (the layouts it accepts are in its
docstring and in docs/harness.md) and the runner scores them as a built-in method's
outputs, GT preparation, resume and reports included. `reconbench report OUT` merges them
with built-in rows (the same --out, or another folder: `reconbench report OUT OTHER`).
"""
from __future__ import annotations

from bench.commands.run import (
    EXIT_STATUS, add_dataset_arguments, add_eval_arguments, add_output_arguments, check_device, run_and_report,
)


def add_arguments(p) -> None:
    import argparse

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = ("layouts under --results, per scene S: S.ply | S/mesh.ply | S/depth/<frame>.png|.npy|.npz "
                "(reconbench's own OUT/<method>/ layout) | <name>/S/... (a whole reconbench results folder)\n\n"
                + EXIT_STATUS.replace("a method crashed on a scene", "a scene's files could not be read or scored"))
    p.add_argument("--name", required=True, help="the rows' method name (the leaderboard prints 'NAME (external)')")
    p.add_argument("--results", required=True, help="folder of outside results (layouts below)")
    p.add_argument("--align", default="none", choices=("none", "sim3", "sim3+icp"),
                   help="results in their own frame and scale: a Sim(3) fit (Umeyama) from the predicted camera "
                        "centres (S/poses/<frame>.txt) to the GT ones, else from the surface to the GT surface; "
                        "+icp refines it by rigid ICP within 10 cm (default none)")
    add_dataset_arguments(p)
    add_eval_arguments(p)
    add_output_arguments(p)


def main(args) -> int:
    from bench.external import ExternalResults
    from bench.results import RunLock, check_writable_dir

    check_device(args.device)
    source = ExternalResults(args.results, args.name, device=args.device, align=args.align)
    out = check_writable_dir(args.out)
    _refuse_built_in_rows(out, args.name)
    with RunLock(out):
        code, _, report = run_and_report(args, [source], (1, 1), out)
    print(report["leaderboard_md"])
    return code


def _refuse_built_in_rows(out, name: str) -> None:
    """--name must not overwrite a built-in method's rows in --out."""
    from store.codec import read_json
    from store.layout import METRICS_FILE, method_dir_name

    folder = out / method_dir_name(name)
    for f in sorted(folder.glob(f"*/{METRICS_FILE}")) if folder.is_dir() else []:
        try:
            row = read_json(f).get("row", {})
        except ValueError:
            continue
        if not row.get("external"):
            raise ValueError(f"--name {name}: {f} holds a row of the built-in method {name!r}; "
                             "pick another --name or another --out")
        break
