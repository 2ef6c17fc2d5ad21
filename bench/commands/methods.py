"""`reconbench methods`: the registry, with a line each and whether it can run here."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("--device", default="cpu", help="device to check availability for (cpu, cuda)")


def main(args) -> int:
    from methods.base import available_methods

    rows = []
    for name, cls in available_methods().items():
        if isinstance(cls, Exception):
            rows.append((name, f"no: failed to load ({type(cls).__name__}: {cls})", ""))
            continue
        ok, why = cls.availability(args.device)
        rows.append((name, "yes" if ok else f"no: {why}", cls.description))
    width = max((len(r[0]) for r in rows), default=4)
    wide = max((len(r[1]) for r in rows), default=3)
    print(f"{'method':<{width}}  {'runs here':<{wide}}  description")
    for name, ok, desc in rows:
        print(f"{name:<{width}}  {ok:<{wide}}  {desc}")
    return 0
