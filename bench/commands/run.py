"""`reconbench run`: methods x scenes of one dataset -> OUT/<method>/<scene>/ and the leaderboard.

With no arguments: every method that can run on the device, on the built-in synthetic
test split (generated on first use). Exit status: EXIT_STATUS below (also in --help).
"""
from __future__ import annotations

import re
import sys
import warnings
from pathlib import Path

from store.row import OK

DEFAULT_OUT = "results"
EXIT_STATUS = """exit status:
  0  every scene of every method has a row, empty reconstructions included (an empty
     mesh, no output, no point left: Prec = Recall = F-score = 0, Acc = Comp at the
     protocol's 1 m cap, counted in the means)
  1  a method crashed on a scene (a failed row with its reason, counted in the means as
     empty, never ranked) or a method named in --methods could not run; the report is
     still written
  2  the run could not start (bad option, missing root, unwritable --out, ...)"""


def add_arguments(p) -> None:
    import argparse

    from methods.precision import PRECISIONS

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = EXIT_STATUS
    add_dataset_arguments(p)
    p.add_argument("--methods", default=None, help="comma-separated method names (default: every one that runs here)")
    add_eval_arguments(p)
    p.add_argument("--precision", default="auto", choices=PRECISIONS,
                   help="learned methods' inference: auto = bf16 where the CPU or GPU computes it fast, else fp32")
    p.add_argument("--shard", default=None,
                   help="K/N: run every N-th scene starting at the K-th; auto: K/N of this Slurm or Grid Engine "
                        "job-array task (docs/cluster.md)")
    p.add_argument("--checkpoint", default=None,
                   help="checkpoint of the one learned method named by --methods, or NAME=PATH pairs "
                        "separated by commas (volumefusion=a.pt,atlas=b.pt)")
    p.add_argument("--config", dest="configs", action="append", default=[], metavar="METHOD=PATH",
                   help="a method's YAML config in place of its default (a path, or a shipped config's name: "
                        "volumefusion=volumefusion/paper.yaml); repeatable")
    p.add_argument("--set", dest="overrides", action="extend", nargs="+", default=[], metavar="METHOD.KEY=VALUE",
                   help="override a field of a method's config, e.g. --set planesweep-tsdf.stereo.num_planes=32; "
                        "METHOD is a name (volumefusion: all its variants) or name:variant "
                        "(volumefusion:conv3d.stage2.chunk_voxels=64); repeatable")
    add_output_arguments(p)


def add_dataset_arguments(p) -> None:
    """The dataset and its frames (shared by run and score)."""
    from bench.commands.reader_options import add_reader_options
    from bench.datasets import dataset_names

    p.add_argument("--dataset", default="synthetic", choices=dataset_names())
    p.add_argument("--root", default=None, help="dataset root (synthetic: generated under --data-dir when absent)")
    p.add_argument("--split", default=None,
                   help="split name, 'all' (every scene under --root) or scene-list file (default: test, and all for "
                        "tum and nerfstudio; scenes of it missing under --root are named in one warning and the "
                        "present ones run)")
    p.add_argument("--scenes", nargs="+", default=None, help="run only these scenes")
    p.add_argument("--quick", action="store_true", help="the quick synthetic benchmark (2 small scenes)")
    p.add_argument("--synthetic-config", default=None, metavar="PATH",
                   help="the synthetic benchmark of this config (a path or a shipped name: synthetic/wide.yaml), "
                        "generated into <data-dir>/synthetic-<name>")
    p.add_argument("--stride", type=int, default=1, help="use every k-th frame of each recording")
    p.add_argument("--key-frames", default=None, metavar="METRES,DEGREES|all",
                   help="keep a frame once the camera moved METRES or turned DEGREES since the last kept one, "
                        "after --stride (Atlas's and NeuralRecon's ScanNet rule); 'all' keeps every frame. "
                        "Default: 0.1,15 on real datasets, all on the synthetic rooms (their generator applies it)")
    p.add_argument("--max-frames", type=int, default=None, help="at most this many frames per scene (after --key-frames)")
    p.add_argument("--data-dir", default=None, help="where the built-in synthetic benchmark is generated")
    add_reader_options(p)


def add_eval_arguments(p) -> None:
    """How rows are scored (shared by run and score)."""
    p.add_argument("--protocol", default="atlas", choices=["atlas", "culled"], help="3D metric protocol")
    p.add_argument("--convention", default="supplement", choices=["supplement", "atlas"],
                   help="AbsRel/SqRel over the prediction (supplement, as printed) or the GT (atlas)")
    p.add_argument("--eval-stride", type=int, default=1, help="score every k-th frame in 2D (default: all)")
    p.add_argument("--thresholds", default="1,2,5,10,20", type=_centimetres, metavar="CM,CM,...",
                   help="the threshold curve: Prec, Recall, F-score at these distances in cm (default 1,2,5,10,20); "
                        "the 5 cm columns stay the paper's")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")


def add_output_arguments(p) -> None:
    """Where results go and what the report draws (shared by run and score)."""
    p.add_argument("--out", default=DEFAULT_OUT, help=f"results folder (default: {DEFAULT_OUT})")
    p.add_argument("--renderer", default="raycast", choices=["raycast", "open3d"], help="mesh pictures")
    p.add_argument("--no-pictures", action="store_true", help="no mesh or depth pictures (tables and charts only)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--debug", action="store_true", help="tracebacks instead of one-line errors")


def parse_checkpoints(spec: str | None, names: list[str] | None) -> dict[str, str]:
    """--checkpoint as {method name: path}: a bare path belongs to the one named method."""
    if not spec:
        return {}
    if "=" not in spec:
        if names is None or len(names) != 1:
            raise ValueError("--checkpoint PATH belongs to one method: name it with --methods NAME, "
                             "or give NAME=PATH pairs")
        return {names[0]: spec}
    out = {}
    for item in spec.split(","):
        name, sep, path = item.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise ValueError(f"--checkpoint: {item!r} is not NAME=PATH")
        if names is not None and name.strip() not in names:
            raise ValueError(f"--checkpoint names {name.strip()!r}, which --methods does not run")
        out[name.strip()] = path.strip()
    return out


def parse_method_configs(items: list[str], overrides: list[str], names: list[str] | None,
                         registered) -> tuple[dict[str, str], dict[str, list[str]]]:
    """--config METHOD=PATH and --set METHOD.KEY=VALUE as ({method: path}, {method: ['KEY=VALUE', ...]}).
    METHOD is a registered name (for all its variants) or name:variant; one that does not
    run is refused."""
    def check(method: str, flag: str, item: str) -> str:
        base = method.partition(":")[0]
        if not method or base not in registered:
            raise ValueError(f"{flag} {item!r}: {method!r} is not a registered method "
                             f"({', '.join(sorted(registered))})")
        runs = names if names is not None else sorted(registered)  # no --methods: the base names run
        if not any(n == method or n.partition(":")[0] == method for n in runs):
            raise ValueError(f"{flag} {item!r}: {method} does not run (--methods {','.join(runs)})")
        return method

    configs: dict[str, str] = {}
    for item in items:
        method, sep, path = item.partition("=")
        if not sep or not path.strip():
            raise ValueError(f"--config {item!r} is not METHOD=PATH")
        configs[check(method.strip(), "--config", item)] = path.strip()
    sets: dict[str, list[str]] = {}
    for item in overrides:
        head = item.partition("=")[0]
        method, dot, key = head.partition(".")
        if "=" not in item or not dot or not key:
            raise ValueError(f"--set {item!r} is not METHOD.KEY=VALUE (e.g. planesweep-tsdf.fusion.voxel_size=0.08)")
        sets.setdefault(check(method.strip(), "--set", item), []).append(item[len(method) + 1:])
    return configs, sets


def method_settings(name: str, configs: dict[str, str], sets: dict[str, list[str]]) -> dict:
    """The config and overrides of method `name` (name:variant): those given for its base
    name first, then those for the variant itself."""
    base = name.partition(":")[0]
    config = configs.get(name, configs.get(base))
    overrides = sets.get(base, []) + (sets.get(name, []) if name != base else [])
    return {"config": config, "overrides": overrides}


def check_device(device: str) -> str:
    """`cpu`, `cuda` or `cuda:N` that exists here; anything else is refused before any work."""
    if not re.fullmatch(r"cpu|cuda(:\d+)?", device or ""):
        raise ValueError(f"--device {device!r}: expected cpu, cuda or cuda:N")
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ValueError(f"--device {device}: no CUDA device here (torch {torch.__version__}); use --device cpu")
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise ValueError(f"--device {device}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return device


def select_methods(names: list[str] | None, device: str, checkpoints: dict[str, str],
                   precision: str = "auto", configs: dict[str, str] | None = None,
                   sets: dict[str, list[str]] | None = None, registry: dict | None = None) -> tuple[list, list[str], bool]:
    """(methods, skipped reasons, whether a requested one failed). Without names: every
    registered method that loads and whose availability() is OK on `device`; learned
    methods (`takes_precision`) run in `precision`; `configs` and `sets` as
    parse_method_configs returns them; `registry`: methods.base.available_methods() where
    the caller has read it already."""
    from methods.base import available_methods, split_name

    registry = available_methods() if registry is None else registry
    explicit = names is not None
    wanted = names if explicit else list(registry)
    methods, skipped, failed = [], [], False
    for name in wanted:
        base = name.partition(":")[0]
        cls = registry.get(base)
        if cls is None:
            known = ", ".join(sorted(registry)) or "none"
            skipped.append(f"{name}: unknown method (registered: {known})")
            failed = True
            continue
        if isinstance(cls, Exception):
            skipped.append(f"{name}: failed to load ({type(cls).__name__}: {cls})")
            failed |= explicit
            continue
        checkpoint = checkpoints.get(name)
        if checkpoint and not getattr(cls, "takes_checkpoint", True):
            raise ValueError(f"--checkpoint {name}={checkpoint}: {name} takes no checkpoint")
        ok, why = cls.availability(device)
        if not ok and not checkpoint:
            skipped.append(f"{name}: {why}")
            failed |= explicit
            continue
        try:
            extra = {"precision": precision} if getattr(cls, "takes_precision", False) else {}
            # only what was asked: a plug-in whose constructor predates config/overrides still loads
            extra.update({k: v for k, v in method_settings(name, configs or {}, sets or {}).items() if v})
            # made from the class already read (load_method would read the registry again)
            methods.append(cls(variant=split_name(name)[1], device=device, checkpoint=checkpoint, **extra))
        except Exception as e:  # noqa: BLE001 - a method that cannot start is reported, not fatal
            skipped.append(f"{name}: cannot start ({type(e).__name__}: {e})")
            failed |= explicit
    return methods, skipped, failed


def run_methods(args, names: list[str] | None) -> tuple[int, Path, dict]:
    """Run `names` (None: every method that runs here) as `args` say; write the report.
    Returns (exit code, results folder, the report's dict)."""
    from bench.results import RunLock, check_writable_dir
    from bench.runner import parse_shard

    # everything a user can get wrong is refused before any work
    shard = parse_shard(args.shard)
    check_device(args.device)
    out = check_writable_dir(args.out)
    checkpoints = parse_checkpoints(args.checkpoint, names)
    from methods.base import available_methods

    registry = available_methods()  # read once per run: the configs are checked against it, the methods made from it
    configs, sets = parse_method_configs(args.configs, args.overrides, names, set(registry))
    with RunLock(out, shard):
        return _run(args, names, shard, checkpoints, out, configs, sets, registry)


def _run(args, names, shard, checkpoints, out: Path, configs, sets, registry=None) -> tuple[int, Path, dict]:
    from methods.precision import describe_precision

    resolved, why = describe_precision(args.precision, args.device)  # the run's first line: it decides speed
    print(f"precision {args.precision} -> {resolved} for the learned methods on {args.device}: {why}", file=sys.stderr)
    methods, skipped, load_failed = select_methods(names, args.device, checkpoints, args.precision, configs, sets,
                                                   registry)
    for line in skipped:
        print(f"skipped {line}", file=sys.stderr)
    if not methods:
        raise ValueError("no method can run" + (" (why: the lines above)" if skipped else ": none registered"))
    return run_and_report(args, methods, shard, out, skipped, load_failed)


def _centimetres(text: str) -> tuple[float, ...]:
    """--thresholds '1,2,5' (cm) -> (0.01, 0.02, 0.05) m."""
    import argparse

    try:
        cm = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of centimetres") from None
    if not cm or any(not (0 < c < 100) for c in cm):
        raise argparse.ArgumentTypeError(f"{text!r}: thresholds must lie between 0 and 100 cm")
    return tuple(c / 100 for c in cm)


def eval_config(args):
    from bench.evaluate import EvalConfig

    return EvalConfig(protocol=args.protocol, convention=args.convention, frame_stride=args.eval_stride,
                      thresholds=args.thresholds)


def open_dataset_from(args):
    """The dataset `args` name, its warnings as one line each."""
    from bench.commands.reader_options import reader_options
    from bench.datasets import DatasetWarning, default_split, open_dataset

    extra = reader_options(args)
    if args.dataset == "synthetic" and args.root is None:
        extra = {"quick": args.quick, "data_dir": args.data_dir, "config": args.synthetic_config}
    elif args.quick or args.synthetic_config:
        print("--quick and --synthetic-config only change the built-in synthetic benchmark; ignored", file=sys.stderr)
    with warnings.catch_warnings(record=True) as caught:  # a partly downloaded split: one line, not a traceback line
        warnings.simplefilter("always", DatasetWarning)
        split = args.split or default_split(args.dataset)
        dataset = open_dataset(args.dataset, root=args.root, split=split, scenes=args.scenes, stride=args.stride,
                               max_frames=args.max_frames, missing="warn", key_frames=args.key_frames or "default",
                               up=args.up, **extra)
    for w in caught:
        if issubclass(w.category, DatasetWarning):
            print(f"warning: {w.message}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return dataset


def run_and_report(args, methods, shard, out: Path, skipped=(), load_failed: bool = False) -> tuple[int, Path, dict]:
    """Run `methods` (built-in or bench.external) on the dataset `args` name; write the report."""
    from bench.datasets.base import describe_frames
    from bench.runner import run_benchmark
    from reports.page import write_report

    eval_cfg = eval_config(args)
    dataset = open_dataset_from(args)
    print(f"{dataset.name}: {len(dataset.scene_names)} scenes, "
          f"{describe_frames(getattr(dataset, 'stride', 1), getattr(dataset, 'key_frames', None))}; "
          f"methods: {', '.join(m.display_name for m in methods)}"
          + (f"; shard {shard[0]}/{shard[1]}" if shard != (1, 1) else ""), file=sys.stderr)
    if hasattr(dataset, "up_checks"):  # a claimed up the cameras contradict, or --up: said before any work
        from bench.runner import shard_scenes

        for scene_id, note in dataset.up_checks(shard_scenes(dataset.scene_names, shard)).items():
            print(f"up: {note}" if scene_id == "*" else f"up: {scene_id}: {note}", file=sys.stderr)
    summary = run_benchmark(dataset, methods, out, eval_cfg, shard=shard, progress=not args.no_progress, device=args.device)
    report = write_report(out, renderer=args.renderer, skipped=list(skipped), pictures=not args.no_pictures)
    report["dataset"] = dataset.name
    print(f"ran {summary.ran}, cached {summary.skipped}, failed {summary.failed}; results in {out}/ "
          f"(report.md, leaderboard.md, leaderboard.csv, scenes.csv, plots/)", file=sys.stderr)
    for row in summary.rows:
        if row.get("status") != OK:
            print(f"FAILED {row['method']} on {row['scene']}: {row.get('error', '')}", file=sys.stderr)
    return (1 if summary.failed or load_failed else 0), out, report


def main(args) -> int:
    names = [n.strip() for n in args.methods.split(",") if n.strip()] if args.methods else None
    code, _, report = run_methods(args, names)
    print(report["leaderboard_md"])
    return code
