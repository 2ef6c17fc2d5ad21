"""Command-line options that only some dataset readers take (`run` and `info` share them)."""
from __future__ import annotations


def add_reader_options(p) -> None:
    g = p.add_argument_group("your own capture (--dataset tum / nerfstudio)")
    g.add_argument("--calibration", default=None, metavar="FILE",
                   help="tum: camera calibration 'fx fy cx cy [k1 k2 p1 p2 [k3]]' in place of TUM's freiburg1/2/3 "
                        "calibration chosen by the sequence name")
    g.add_argument("--depth-unit", default=None, metavar="UNIT",
                   help="nerfstudio: unit of the depth files: mm (default, as nerfstudio), cm, m, or metres per "
                        "stored unit (0.0002 for 1/5000 m)")
    g.add_argument("--gt-mesh", default=None, metavar="FILE",
                   help="nerfstudio: the capture's GT mesh (in the frame of transform_matrix); without depth files "
                        "the GT depth is rendered from it")


def reader_options(args) -> dict:
    """The reader options given on the command line (None where not given)."""
    return {"calibration": args.calibration, "depth_unit": args.depth_unit, "gt_mesh": args.gt_mesh}
