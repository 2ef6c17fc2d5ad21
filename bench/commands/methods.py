"""`reconbench methods`: the registry, with a line each and whether it can run here."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("--device", default="cpu", help="device to check availability for (cpu, cuda)")


def main(args) -> int:
    from methods.base import available_methods
    from methods.learned import LearnedMethod

    rows = []
    methods = available_methods()
    for name, cls in methods.items():
        if isinstance(cls, Exception):
            rows.append((name, "no", "", f"failed to load ({type(cls).__name__}: {cls})"))
            continue
        ok, why = cls.availability(args.device)
        rows.append((name, "yes" if ok else "no", cls.description, why))
    width = max((len(r[0]) for r in rows), default=6)
    print(f"{'method':<{width}}  runs here  description")
    for name, ok, desc, why in rows:
        print(f"{name:<{width}}  {ok:<9}  {desc}")
        if why:
            print(f"{'':<{width}}  {'':<9}  why not: {why}")
        variants = getattr(methods[name], "variant_names", ())
        if variants:
            print(f"{'':<{width}}  {'':<9}  variants: {', '.join(f'{name}:{v}' for v in variants)}")
        config_cls = getattr(methods[name], "config_cls", None)
        if config_cls is not None:
            default = getattr(methods[name], "default_config", None)
            base = "the checkpoint's" if issubclass(methods[name], LearnedMethod) else (default or "the defaults")
            print(f"{'':<{width}}  {'':<9}  config: {config_cls.__name__}, {base}; "
                  f"`run --set {name}.FIELD=VALUE`, `--config {name}=PATH`")
    return 0
