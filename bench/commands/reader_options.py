"""Command-line options of the dataset readers (`run`, `score` and `info` share them): the
flags each registered reader declares in its `options` (bench.datasets.base.ReaderOption),
made once per option name, and `--up`."""
from __future__ import annotations


def add_reader_options(p) -> None:
    from bench.datasets import UP_CHOICES, reader_classes

    g = p.add_argument_group("reader options (only the readers named in each option's help take it)")
    seen: dict[str, list[str]] = {}
    helps = {}
    for name, cls in reader_classes().items():
        for opt in cls.options:
            seen.setdefault(opt.name, []).append(name)
            helps.setdefault(opt.name, opt)
    for key, readers in seen.items():
        opt = helps[key]
        g.add_argument(opt.flag, dest=key, default=None, metavar=opt.metavar,
                       help=opt.help + ("" if len(readers) == 1 else f" ({', '.join(readers)})"))
    g.add_argument("--up", default=None, choices=tuple(UP_CHOICES),
                   help="the world's up direction, forced: z, y, -y, or 'cameras' (estimated from the poses). "
                        "Default: the reader's claim (ScanNet: z) where it lies within 30 deg of the cameras' "
                        "estimate, else the estimate (said on stderr and in the rows)")


def reader_options(args) -> dict:
    """The reader options given on the command line (those not given left out); one that the
    dataset's reader does not take is left in, for open_dataset to refuse in one line."""
    from bench.datasets import reader_classes

    names = {o.name for cls in reader_classes().values() for o in cls.options}
    return {k: getattr(args, k, None) for k in sorted(names) if getattr(args, k, None) is not None}
