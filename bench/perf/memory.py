"""memory: peak resident memory of each method on long captures (does it grow with the
frame count?).

For each --frames count a synthetic capture is written in TUM's layout (bench.perf.capture:
--unique views walked back and forth, so a long capture is cheap to write), and each
method reconstructs it in a fresh process (`reconbench perf memory --child METHOD`), whose
peak RSS the kernel reports when it ends (wait4's ru_maxrss): nothing earlier in this
process, and no other method, counts. `reader` is the baseline: a process that imports
the methods and reads every key frame without reconstructing anything.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from bench.memory import PeakMemory
from bench.perf.capture import (add_method_arguments, load_methods, method_names, parse_sizes, read_capture,
                                synthetic_scene, write_tum_capture)

BASELINE = "reader"


def add_arguments(p) -> None:
    p.add_argument("--frames", default="300,3000", help="frame counts of the captures (default 300,3000)")
    p.add_argument("--size", default="480x640", help="HEIGHTxWIDTH (default 480x640)")
    p.add_argument("--unique", type=int, default=30, help="distinct views the capture walks over (default 30)")
    p.add_argument("--dwell", type=int, default=10,
                   help="frames at each view (default 10: a 30 Hz camera moving 0.3 m/s, one key frame in 10)")
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)  # the measured process's own call
    p.add_argument("--capture", default=None, help=argparse.SUPPRESS)
    add_method_arguments(p)


def _child(args) -> int:
    """In the measured process: reconstruct the capture with one method, print one JSON line."""
    import torch

    torch.set_num_threads(args.threads)
    root = args.capture
    scene = read_capture(root, os.path.join(root, "calibration.txt"))
    methods = load_methods(None if args.child == BASELINE else [args.child], args.device, args.precision)
    start = time.perf_counter()
    with PeakMemory(args.device) as memory:  # from here on: what the frames and the method add
        if args.child == BASELINE:
            for _ in scene:
                pass
            faces = 0
        else:
            rec = methods[0].reconstruct(scene, progress=False)
            faces = 0 if rec.mesh is None else len(rec.mesh.faces)
    print(json.dumps({"key_frames": len(scene), "seconds": time.perf_counter() - start, "faces": faces,
                      "run_peak_mb": memory.high_water_mb}))
    return 0


def measure(name: str, capture: str, args) -> dict:
    """Run one method on `capture` in a fresh process: its JSON line plus `peak_mb`."""
    cmd = [sys.executable, "-m", "bench", "perf", "memory", "--child", name, "--capture", capture,
           "--threads", str(args.threads), "--device", args.device, "--precision", args.precision]
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True)
        _, status, usage = os.wait4(proc.pid, 0)  # this child's own rusage: its peak RSS
        proc.returncode = code = os.waitstatus_to_exitcode(status)
        out.seek(0), err.seek(0)
        stdout, stderr = out.read(), err.read()
    if code != 0:
        last = (stderr.strip().splitlines() or ["no output"])[-1]
        return {"error": f"exit {code}: {last}"}
    row = json.loads(stdout.strip().splitlines()[-1])
    row["peak_mb"] = usage.ru_maxrss / 1024  # kB on Linux
    return row


def main(args) -> int:
    if args.child:
        return _child(args)
    counts = [int(x) for x in args.frames.split(",") if x.strip()]
    if not counts or min(counts) < 2:
        raise ValueError(f"--frames {args.frames!r}: frame counts of at least 2")
    (hw,) = parse_sizes(args.size)
    names = [BASELINE] + [m.display_name for m in load_methods(method_names(args.methods), args.device, args.precision)]
    print(f"peak RSS (MB) of a process reconstructing a {hw[0]}x{hw[1]} TUM-layout capture "
          f"({args.threads} threads; {args.dwell} frames a view; key frames by the reader's default rule)")
    print("(peak MB: the whole process, start-up and reading the capture's lists included; run MB: the "
          "high-water mark while it reads the key frames and reconstructs, bench.memory.PeakMemory)")
    print(f"{'method':<26}{'frames':>8}{'key frames':>12}{'peak MB':>10}{'run MB':>9}{'seconds':>10}")
    views = synthetic_scene(hw, min(args.unique, max(counts)), args.seed)  # rendered once for every count
    for count in counts:
        with tempfile.TemporaryDirectory() as tmp:
            write_tum_capture(tmp, hw, count, args.seed, unique=args.unique, views=views, dwell=args.dwell)
            for name in names:
                row = measure(name, tmp, args)
                if "error" in row:
                    print(f"{name:<26}{count:>8}  {row['error']}", flush=True)
                else:
                    print(f"{name:<26}{count:>8}{row['key_frames']:>12}{row['peak_mb']:>10.0f}"
                          f"{row['run_peak_mb']:>9.0f}{row['seconds']:>10.1f}", flush=True)
    return 0
