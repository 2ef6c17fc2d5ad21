"""`reconbench check-metrics MODULE:FUNCTION --kind mesh|depth|tsdf`: run the analytic
cases of metrics.fixtures against someone's metric function and print a pass/fail table.

The function is called as
  mesh:  fn(pred_points (N x 3), gt_points (M x 3), **options) -> dict
  depth: fn(pred_m (H x W), gt_m (H x W), **options) -> dict
  tsdf:  fn(pred, gt, **options) -> dict or float (the L1); two X x Y x Z arrays on one
         grid (--inputs arrays, the default) or two geometry.types.TSDFVolume
         (--inputs volumes; only then do the grid-alignment cases run)
MODULE is an importable module or a path to a .py file. `--map their_key=our_key`
renames its output keys. Exit status 1 if any check fails.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

from metrics.fixtures import KINDS, REQUIRED, Case, cases


def add_arguments(p) -> None:
    p.add_argument("function", metavar="MODULE:FUNCTION", help="e.g. mypkg.eval:eval_mesh or path/to/eval.py:eval_mesh")
    p.add_argument("--kind", required=True, choices=KINDS, help="which cases to run")
    p.add_argument("--map", action="append", default=[], metavar="THEIR=OUR",
                   help="map an output key of the function to ours (repeatable), e.g. dist1=acc")
    p.add_argument("--convention", choices=("supplement", "atlas"), default="supplement",
                   help="depth: which AbsRel / SqRel convention the expected values follow")
    p.add_argument("--inputs", choices=("arrays", "volumes"), default="arrays",
                   help="tsdf: hand the function bare arrays or TSDFVolume objects")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="keyword argument passed to the function (repeatable, YAML value)")
    p.add_argument("--case", default=None, help="run only cases whose name contains this")


def load_function(spec: str) -> Callable:
    """The callable named by 'module:function' or 'path/to/file.py:function'."""
    if ":" not in spec:
        raise ValueError(f"check-metrics: {spec!r} is not MODULE:FUNCTION")
    module_name, func_name = spec.rsplit(":", 1)
    if module_name.endswith(".py") or "/" in module_name:
        path = Path(module_name)
        if not path.is_file():
            raise FileNotFoundError(f"check-metrics: {path} does not exist")
        mod_spec = importlib.util.spec_from_file_location(f"_check_metrics_{path.stem}", path)
        module = importlib.util.module_from_spec(mod_spec)
        sys.path.insert(0, str(path.parent.resolve()))
        try:
            mod_spec.loader.exec_module(module)
        finally:
            sys.path.pop(0)
    else:
        try:
            module = importlib.import_module(module_name)
        except ImportError as e:
            raise ValueError(f"check-metrics: cannot import {module_name!r} ({e})") from e
    fn = getattr(module, func_name, None)
    if not callable(fn):
        raise ValueError(f"check-metrics: {module_name} has no function {func_name!r}")
    return fn


def parse_pairs(items: list[str], what: str) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"check-metrics: {what} {item!r} is not KEY=VALUE")
        key, value = item.split("=", 1)
        out[key.strip()] = value.strip()
    return out


def _arguments(case: Case, inputs: str) -> tuple:
    if case.kind == "mesh":
        return case.inputs["pred_points"], case.inputs["gt_points"]
    if case.kind == "depth":
        return case.inputs["pred_m"], case.inputs["gt_m"]
    pred, gt = case.inputs["pred"], case.inputs["gt"]
    if inputs == "volumes":
        return pred, gt
    return pred.tsdf, gt.tsdf


def _outputs(result, kind: str, key_map: dict) -> dict:
    if kind == "tsdf" and not isinstance(result, dict):
        result = {"l1": result}
    if not isinstance(result, dict):
        raise ValueError(f"returned {type(result).__name__}, expected a dict of metrics")
    return {key_map.get(k, k): v for k, v in result.items()}


def run_checks(
    fn: Callable,
    kind: str,
    key_map: dict | None = None,
    convention: str = "supplement",
    inputs: str = "arrays",
    options: dict | None = None,
    name_filter: str | None = None,
) -> list[dict]:
    """One row per (case, metric): case, kind, metric, expected, got, tolerance, result
    (PASS, FAIL or SKIP) and note."""
    rows = []
    for case in cases(kind):
        if name_filter and name_filter not in case.name:
            continue
        if kind == "depth" and case.options.get("convention") != convention:
            continue
        base = dict(case=case.name, kind=kind, tolerance="")
        if kind == "tsdf" and case.needs_volumes and inputs != "volumes":
            rows.append(dict(base, metric="*", expected="", got="", result="SKIP", note="needs --inputs volumes"))
            continue
        try:
            got = _outputs(fn(*_arguments(case, inputs), **(options or {})), kind, key_map or {})
            error = None
        except Exception as e:  # a user's function may fail in any way: report, go on
            got, error = {}, f"{type(e).__name__}: {e}"
        for key, want in case.expected.items():
            row = dict(base, metric=key, expected=want, got="", tolerance=case.tol(key))
            if error is not None:
                rows.append(dict(row, got="error", result="FAIL", note=error[:120]))
            elif key not in got:
                required = key in REQUIRED[kind]
                rows.append(dict(row, result="FAIL" if required else "SKIP", note="not returned"))
            else:
                ok = case.check(key, got[key])
                rows.append(dict(row, got=got[key], result="PASS" if ok else "FAIL", note=""))
    return rows


def _fmt(value) -> str:
    if isinstance(value, str):
        return value
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    return "inf" if np.isinf(v) else f"{v:.6g}"


def format_table(rows: list[dict]) -> str:
    header = ("case", "kind", "metric", "expected", "got", "tolerance", "result")
    body = [(r["case"], r["kind"], r["metric"], _fmt(r["expected"]), _fmt(r["got"]), _fmt(r["tolerance"]),
             r["result"] + (f" ({r['note']})" if r.get("note") else "")) for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)) for b in body]
    return "\n".join(lines)


def main(args) -> int:
    fn = load_function(args.function)
    key_map = parse_pairs(args.map, "--map")
    options = {k: yaml.safe_load(v) for k, v in parse_pairs(args.option, "--option").items()}
    rows = run_checks(fn, args.kind, key_map, args.convention, args.inputs, options, args.case)
    if not rows:
        raise ValueError(f"check-metrics: no {args.kind} case matches {args.case!r}")
    print(format_table(rows))
    n = {r: sum(row["result"] == r for row in rows) for r in ("PASS", "FAIL", "SKIP")}
    print(f"\n{args.function} ({args.kind}): {n['PASS']} passed, {n['FAIL']} failed, {n['SKIP']} skipped")
    return 1 if n["FAIL"] else 0
