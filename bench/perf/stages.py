"""stages: where a key frame's time goes, per method: reading, resizing, feature
extraction, cost volume, fusion, meshing and evaluation.

A synthetic capture is written in TUM's layout at --size (so reading decodes real PNGs)
and read as `--dataset tum` reads it, with the synthetic room's GT mesh; each method
reconstructs it and the harness's evaluation scores it. The stages are timed from the
outside: the functions of STAGES are wrapped for the run (every module that holds them,
then restored), so nothing inside a method changes and its results are the same. A
stage's time is exclusive (CPU seconds of all threads while it runs, minus the stages
it calls), so the columns add up to the total; `other` is what no stage covers.
"""
from __future__ import annotations

import functools
import importlib
import sys
import tempfile
import time
from contextlib import contextmanager

from bench.perf.capture import (add_method_arguments, load_methods, method_names, parse_sizes, read_capture,
                                write_tum_capture)

# stage -> the callables ("module:attribute[.attribute]") it covers; missing ones are skipped
STAGES = {
    "reading": (),  # the scene's own load_frame (and its reference recording's), wrapped per scene
    "resizing": ("geometry.types:Frame.color_at", "geometry.types:Frame.depth_at"),
    "features": ("methods.volumetric.features:FeatureExtractor.forward",
                 "methods.volumetric.pretrained:PretrainedFeatureExtractor.forward"),
    # stage 1's network outside its feature extractor builds and regularises the cost volume
    "cost volume": ("methods.volumefusion.stage1:Stage1Net.forward",
                    "methods.volumefusion.cost_volume:build_cost_volume",
                    "methods.stereo.zncc:sweep_reference", "methods.stereo.zncc:consistency_count"),
    "fusion": ("geometry.tsdf:TSDFIntegrator.integrate", "methods.volumefusion.stage2:Stage2Net.infer",
               "methods.atlas:AtlasNet.infer"),
    "meshing": ("geometry.tsdf:tsdf_to_mesh",),
    "evaluation": ("bench.evaluate:evaluate",),
}
PROJECT = ("bench", "methods", "geometry", "metrics")  # the packages whose modules may hold a stage's callable


class StageTimer:
    """Exclusive CPU seconds per stage over the calls it wraps (a stack: a stage called
    inside another pauses the outer one)."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._stack: list[list] = []  # [stage, started at]

    def wrap(self, stage: str, fn):
        @functools.wraps(fn)
        def timed(*args, **kwargs):
            now = time.process_time()
            if self._stack:
                outer = self._stack[-1]
                self.seconds[outer[0]] = self.seconds.get(outer[0], 0.0) + now - outer[1]
            self._stack.append([stage, now])
            try:
                return fn(*args, **kwargs)
            finally:
                end = time.process_time()
                name, start = self._stack.pop()
                self.seconds[name] = self.seconds.get(name, 0.0) + end - start
                if self._stack:
                    self._stack[-1][1] = end

        timed.__wrapped_stage__ = fn
        return timed


def _resolve(spec: str):
    """(owner, attribute name, callable) of 'module:Class.attr', or None where absent."""
    module, _, path = spec.partition(":")
    try:
        owner = importlib.import_module(module)
    except ImportError:
        return None
    *parents, name = path.split(".")
    for p in parents:
        owner = getattr(owner, p, None)
    fn = getattr(owner, name, None) if owner is not None else None
    return (owner, name, fn) if callable(fn) else None


@contextmanager
def timed_stages(timer: StageTimer):
    """STAGES' callables wrapped by `timer` wherever the project's modules hold them."""
    patched = []
    for stage, specs in STAGES.items():
        for spec in specs:
            found = _resolve(spec)
            if found is None:
                continue
            owner, name, fn = found
            wrapper = timer.wrap(stage, fn)
            holders = [(owner, name)]
            if not isinstance(owner, type):  # a function: every module that imported it by name
                holders += [(m, a) for m_name, m in list(sys.modules.items())
                            if m is not None and m_name.split(".")[0] in PROJECT and m is not owner
                            for a, v in list(vars(m).items()) if v is fn]
            for holder, attr in holders:
                patched.append((holder, attr, getattr(holder, attr)))
                setattr(holder, attr, wrapper)
    try:
        yield timer
    finally:
        for holder, attr, original in reversed(patched):
            setattr(holder, attr, original)


def add_arguments(p) -> None:
    p.add_argument("--size", default="480x640", help="HEIGHTxWIDTH of the capture (default 480x640)")
    p.add_argument("--frames", type=int, default=20, help="frames of the capture (default 20)")
    add_method_arguments(p)


def main(args) -> int:
    import torch

    import bench.evaluate as evaluation  # called through the module: the wrapped function

    torch.set_num_threads(args.threads)
    (hw,) = parse_sizes(args.size)
    methods = load_methods(method_names(args.methods), args.device, args.precision)
    names = list(STAGES)
    print(f"CPU s per key frame by stage ({hw[0]}x{hw[1]} TUM-layout capture, {args.threads} threads, "
          f"device {args.device}; exclusive: a stage's calls to another count there)")
    print(f"{'method':<26}{'frames':>7}" + "".join(f"{n:>12}" for n in names) + f"{'other':>9}{'total':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        root, calibration, views = write_tum_capture(tmp, hw, args.frames, args.seed, unique=args.frames)
        for method in methods:
            scene = read_capture(root, calibration)
            scene.gt_mesh = views.mesh()  # the capture's world is the synthetic room's
            timer = StageTimer()
            for s in {id(x): x for x in (scene, scene.reference) if x is not None}.values():
                s.load_frame = timer.wrap("reading", s.load_frame)
            start = time.process_time()
            with timed_stages(timer):
                rec = method.reconstruct(scene, progress=False)
                evaluation.evaluate(rec, scene, evaluation.EvalConfig(), device=args.device)
            total = time.process_time() - start
            n = len(scene)
            cells = "".join(f"{timer.seconds.get(s, 0.0) / n:>12.3f}" for s in names)
            other = total - sum(timer.seconds.values())
            print(f"{method.display_name:<26}{n:>7}{cells}{other / n:>9.3f}{total / n:>9.3f}")
    return 0
