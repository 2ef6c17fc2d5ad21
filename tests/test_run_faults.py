"""`reconbench run` under faults: one scene never stops the run, no stale row is ever
reported, OS errors and bad options are one line, one writer per results folder."""
import contextlib
import dataclasses
import errno
import importlib
import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from bench.cli import main
from bench.evaluate import EvalConfig
from bench.runner import run_benchmark
from methods.base import Method, Reconstruction, registered_methods


@pytest.fixture
def register():
    """register(**{name: Method subclass}): methods registered beside the installed ones
    until the test ends (methods.base.registered_methods)."""
    with contextlib.ExitStack() as stack:
        yield lambda **classes: stack.enter_context(registered_methods(classes))


class GTMesh(Method):
    """The GT mesh itself; counts its calls."""

    name = "gt-mesh"
    description = "test method"
    calls = 0

    def __init__(self, variant=None, device="cpu", checkpoint=None, config=None):
        super().__init__(variant, device, checkpoint, config if config is not None else {"version": 1})

    def reconstruct(self, scene, progress=False):
        GTMesh.calls += 1
        return Reconstruction(mesh=scene.mesh())


class TinyDataset:
    """In-memory rendered rooms (8 frames, 60 x 80); `edit(scene)` may break one."""

    name = "tiny"

    def __init__(self, n=3, edit=None):
        from bench.synthetic import make_scene

        self.scenes = {f"room{i}": make_scene(seed=i, n_frames=8, hw=(60, 80), name=f"room{i}") for i in range(n)}
        if edit:
            self.scenes = {k: edit(v) for k, v in self.scenes.items()}
        self.scene_names = list(self.scenes)

    def load_scene(self, name):
        return self.scenes[name]


def _raise(msg):
    raise ValueError(msg)


# ---------------------------------------------------------------- item 3: one scene never stops the run


def test_a_corrupt_gt_mesh_in_the_first_scene_is_that_scenes_failed_row(tmp_path):
    def edit(scene):
        if scene.name != "room0":
            return scene
        return dataclasses.replace(scene, gt_mesh=None, load_gt_mesh=lambda: _raise("room0_vh_clean_2.ply: bad PLY header"))

    summary = run_benchmark(TinyDataset(edit=edit), [GTMesh()], tmp_path, EvalConfig(frame_stride=4), progress=False)
    by_scene = {r["scene"]: r for r in summary.rows}
    assert by_scene["room0"]["status"] == "failed" and "bad PLY header" in by_scene["room0"]["error"]
    assert by_scene["room1"]["status"] == by_scene["room2"]["status"] == "ok"
    assert json.loads((tmp_path / "gt-mesh" / "room0" / "metrics.json").read_text())["row"]["status"] == "failed"


def test_a_corrupt_frame_read_for_the_preview_fails_that_scene_not_the_run(tmp_path):
    def edit(scene):
        if scene.name != "room0":
            return scene
        load = scene.load_frame
        bad = scene.frame_ids[0]

        def load_frame(fid):
            return _raise(f"depth/{fid}.png: truncated PNG") if fid == bad else load(fid)

        # GT TSDF given by the dataset, so that the preview is the first reader of the frame
        from geometry.types import TSDFVolume

        gt = TSDFVolume(np.zeros(3), 0.04, np.ones((4, 4, 4), np.float32), np.zeros((4, 4, 4), np.float32))
        return dataclasses.replace(scene, load_frame=load_frame, gt_tsdf=gt)

    summary = run_benchmark(TinyDataset(edit=edit), [GTMesh()], tmp_path, EvalConfig(frame_stride=4), progress=False)
    by_scene = {r["scene"]: r for r in summary.rows}
    assert by_scene["room0"]["status"] == "failed" and "truncated PNG" in by_scene["room0"]["error"]
    assert "no preview pictures" in by_scene["room0"]["notes"]
    assert by_scene["room1"]["status"] == by_scene["room2"]["status"] == "ok"


class ReturnsNone(GTMesh):
    name = "returns-none"

    def reconstruct(self, scene, progress=False):
        return None


class Exits(GTMesh):
    name = "exits"

    def reconstruct(self, scene, progress=False):
        if scene.name == "room0":
            sys.exit(3)
        return super().reconstruct(scene, progress)


def test_a_method_returning_none_or_calling_sys_exit_fails_its_scene_and_the_run_goes_on(tmp_path):
    summary = run_benchmark(TinyDataset(), [Exits(), ReturnsNone(), GTMesh()], tmp_path, EvalConfig(frame_stride=4),
                            progress=False)
    rows = {(r["method"], r["scene"]): r for r in summary.rows}
    assert len(rows) == 9
    assert rows["exits", "room0"]["status"] == "failed" and "sys.exit(3)" in rows["exits", "room0"]["error"]
    assert rows["exits", "room1"]["status"] == "ok"
    for s in ("room0", "room1", "room2"):
        assert rows["returns-none", s]["status"] == "failed"
        assert rows["returns-none", s]["error"] == "method returned NoneType, not a Reconstruction"
        assert rows["gt-mesh", s]["status"] == "ok"


def test_cli_run_writes_its_report_when_methods_exit_or_return_none(quick_data, tmp_path, register):
    class ExitsQuick(Exits):
        def reconstruct(self, scene, progress=False):
            if scene.name == "synth_test_0000":
                sys.exit("giving up")
            return Reconstruction(mesh=scene.mesh())

    register(exits=ExitsQuick, **{"returns-none": ReturnsNone})
    code = main(["run", "--quick", "--data-dir", str(quick_data), "--out", str(tmp_path), "--no-progress",
                 "--eval-stride", "10", "--methods", "exits,returns-none", "--no-pictures"])
    assert code == 1
    rows = pd.read_csv(tmp_path / "scenes.csv")
    assert len(rows) == 4
    report = (tmp_path / "report.md").read_text()
    assert "exits on synth_test_0000: method called sys.exit('giving up')" in report
    assert "returns-none on synth_test_0001: method returned NoneType" in report


# ---------------------------------------------------------------- item 4: no stale row


def _small_root(path, seed):
    from bench.synthetic import generate_split
    from bench.synthetic.config import SyntheticConfig

    cfg = SyntheticConfig(test_scenes=2, frames=8, color_hw=(48, 64), depth_hw=(48, 64), gt_ray_hw=(48, 64), seed=seed)
    return generate_split(path, "test", cfg, progress=False)


@pytest.fixture(scope="module")
def small_roots(tmp_path_factory):
    """Two synthetic roots (2 scenes x 8 frames, 48 x 64) with the same scene names."""
    d = tmp_path_factory.mktemp("roots")
    return _small_root(d / "a", 0), _small_root(d / "b", 1)


def _run(root, out, methods=None, **kw):
    from bench.datasets import open_dataset

    ds = open_dataset("synthetic", root=root, split="test", **kw)
    return run_benchmark(ds, methods or [GTMesh()], out, EvalConfig(frame_stride=4), progress=False)


def test_a_row_made_from_other_frames_is_recomputed_never_shown(small_roots, tmp_path):
    a, b = small_roots
    first = _run(a, tmp_path, max_frames=3)
    assert (first.ran, first.skipped) == (2, 0) and all(r["frames"] == 3 for r in first.rows)
    full = _run(a, tmp_path)  # without --max-frames: every frame, not the cached 3-frame rows
    assert (full.ran, full.skipped) == (2, 0) and all(r["frames"] == 8 for r in full.rows)
    assert _run(a, tmp_path).skipped == 2  # the same run again is cached
    strided = _run(a, tmp_path, stride=3)
    assert (strided.ran, strided.skipped) == (2, 0) and all(r["frames"] == 3 for r in strided.rows)
    other_root = _run(b, tmp_path)  # same scene names, other data
    assert (other_root.ran, other_root.skipped) == (2, 0)
    assert _run(b, tmp_path).skipped == 2
    stored = json.loads((tmp_path / "gt-mesh" / "synth_test_0000" / "metrics.json").read_text())["cache_key"]
    assert stored["scene"]["root"] == str(b.resolve()) and stored["scene"]["frames"] == 8


def test_a_change_of_the_methods_code_or_checkpoint_reruns_its_scenes(small_roots, tmp_path, monkeypatch):
    a, _ = small_roots
    pkg = tmp_path / "plugin"
    pkg.mkdir()
    src = pkg / "i13b_plugin_method.py"
    code = ("from methods.base import Method, Reconstruction\n"
            "class Plugin(Method):\n"
            "    name = 'plugin'\n"
            "    def reconstruct(self, scene, progress=False):\n"
            "        return Reconstruction(mesh=scene.mesh())  # VERSION\n")
    src.write_text(code.replace("VERSION", "v1"))
    monkeypatch.syspath_prepend(str(pkg))
    mod = importlib.import_module("i13b_plugin_method")
    out = tmp_path / "out"
    assert _run(a, out, [mod.Plugin()]).ran == 2
    assert _run(a, out, [mod.Plugin()]).skipped == 2
    src.write_text(code.replace("VERSION", "v2: a fix"))
    mod = importlib.reload(mod)
    assert _run(a, out, [mod.Plugin()]).ran == 2  # another version of the code: its rows are stale
    helper = pkg / "i13b_plugin_helper.py"  # a module of its own that the method imports
    helper.write_text("SCALE = 1.0\n")
    src.write_text(code.replace("VERSION", "v3").replace("class Plugin", "import i13b_plugin_helper\nclass Plugin"))
    mod = importlib.reload(mod)
    assert _run(a, out, [mod.Plugin()]).ran == 2
    assert _run(a, out, [mod.Plugin()]).skipped == 2
    helper.write_text("SCALE = 1.01  # changed\n")
    assert _run(a, out, [mod.Plugin()]).ran == 2  # the helper's code is part of the method's version
    ckpt = tmp_path / "w.pt"
    ckpt.write_bytes(b"weights 1")
    assert _run(a, out, [mod.Plugin(checkpoint=str(ckpt))]).ran == 2
    ckpt.write_bytes(b"weights 2")
    assert _run(a, out, [mod.Plugin(checkpoint=str(ckpt))]).ran == 2  # the checkpoint's hash is in the key


def test_cli_run_without_max_frames_after_one_with_it_reports_fresh_rows(quick_data, tmp_path, register, capsys):
    register(**{"gt-mesh": GTMesh})
    args = ["run", "--quick", "--data-dir", str(quick_data), "--out", str(tmp_path), "--no-progress",
            "--eval-stride", "10", "--methods", "gt-mesh"]
    assert main(args + ["--max-frames", "3"]) == 0
    capsys.readouterr()
    assert main(args) == 0
    assert "ran 2, cached 0" in capsys.readouterr().err
    assert set(pd.read_csv(tmp_path / "scenes.csv")["frames"]) == {20}
    cams = json.loads((tmp_path / "previews" / "synthetic" / "synth_test_0000" / "cameras.json").read_text())
    assert cams["fingerprint"]["frames"] == 20  # the pictures follow the frames too


# ---------------------------------------------------------------- item 9: one-line errors, checked up front


def _no_dataset(monkeypatch):
    import bench.datasets

    def refuse(*a, **k):
        raise AssertionError("the dataset was opened before the options were checked")

    monkeypatch.setattr(bench.datasets, "open_dataset", refuse)


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], err
    return lines[0]


def test_out_that_is_a_file_or_cannot_be_written_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    _no_dataset(monkeypatch)
    f = tmp_path / "results.txt"
    f.write_text("not a folder")
    assert main(["run", "--methods", "gt-tsdf", "--out", str(f), "--no-progress"]) == 2
    _one_line_error(capsys, "is a file, not a folder")
    import tempfile

    def read_only(*a, **k):
        raise PermissionError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    assert main(["run", "--methods", "gt-tsdf", "--out", str(tmp_path / "ro"), "--no-progress"]) == 2
    _one_line_error(capsys, "is not writable", "Read-only file system")


def test_a_full_disk_mid_run_is_one_line(quick_data, tmp_path, monkeypatch, register, capsys):
    import store.codec
    import store.files

    def full(path, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    register(**{"gt-mesh": GTMesh})
    for module, name in ((store.codec, "atomic_write_text"), (store.files, "atomic_write_text"),
                         (store.files, "atomic_write")):  # every file the store writes
        monkeypatch.setattr(module, name, full)
    code = main(["run", "--quick", "--data-dir", str(quick_data), "--out", str(tmp_path), "--no-progress",
                 "--eval-stride", "10", "--methods", "gt-mesh"])
    assert code == 2
    _one_line_error(capsys, "No space left on device", str(tmp_path))


def test_bad_devices_are_refused_up_front(tmp_path, monkeypatch, capsys):
    import torch

    _no_dataset(monkeypatch)
    assert main(["run", "--methods", "gt-tsdf", "--out", str(tmp_path), "--device", "bogus"]) == 2
    _one_line_error(capsys, "--device 'bogus'", "cpu, cuda or cuda:N")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main(["run", "--methods", "gt-tsdf", "--out", str(tmp_path), "--device", "cuda"]) == 2
    _one_line_error(capsys, "--device cuda: no CUDA device here")
    assert main(["train", "--method", "volumefusion-stage1", "--out", str(tmp_path / "t"), "--device", "cuda:1"]) == 2
    _one_line_error(capsys, "no CUDA device here")


def test_a_set_value_that_is_not_yaml_is_one_line(tmp_path, capsys):
    assert main(["train", "--method", "volumefusion-stage1", "--set", "train.lr=[1", "--out", str(tmp_path)]) == 2
    _one_line_error(capsys, "train.lr=[1", "is not a value")


# ---------------------------------------------------------------- item 12: checkpoints and locks


def test_checkpoint_is_refused_for_a_method_that_takes_none(tmp_path, monkeypatch, capsys):
    _no_dataset(monkeypatch)
    (tmp_path / "w.pt").write_bytes(b"x")
    assert main(["run", "--methods", "gt-tsdf", "--checkpoint", str(tmp_path / "w.pt"), "--out", str(tmp_path)]) == 2
    _one_line_error(capsys, "gt-tsdf takes no checkpoint")


def test_an_unsafe_checkpoint_is_one_line_said_once(tmp_path, monkeypatch, capsys):
    import pickle

    from methods.checkpoint import FORMAT_VERSION

    class Evil:
        def __reduce__(self):
            return (os.system, ("true",))

    p = tmp_path / "evil.pt"
    p.write_bytes(pickle.dumps({"format_version": FORMAT_VERSION, "task": "volumefusion", "config": {},
                                "model": Evil()}, protocol=2))
    _no_dataset(monkeypatch)
    assert main(["run", "--methods", "volumefusion", "--checkpoint", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("holds code") == 1 and "weights_only" not in err and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 3 and lines[0].startswith("precision ")  # the precision line, the method skipped, the error


def test_a_second_run_into_the_same_folder_is_refused_and_a_stale_lock_is_taken_over(tmp_path, monkeypatch, capsys):
    import socket

    from bench.results import ResultsLocked, RunLock

    out = tmp_path / "out"
    out.mkdir()
    with RunLock(out):
        with pytest.raises(ResultsLocked, match="in use by another reconbench run"):
            RunLock(out).__enter__()
        with pytest.raises(ResultsLocked):
            RunLock(out, (1, 2)).__enter__()
    with RunLock(out, (1, 2)), RunLock(out, (2, 2)):  # shards of a job array share one folder
        with pytest.raises(ResultsLocked):
            RunLock(out).__enter__()
        with pytest.raises(ResultsLocked):
            RunLock(out, (2, 2)).__enter__()
    assert not list(out.glob(".*.lock"))  # every lock released
    # a live run's lock stops the CLI at once, with a message
    _no_dataset(monkeypatch)
    (out / ".reconbench-run.lock").write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname()}))
    assert main(["run", "--methods", "gt-tsdf", "--out", str(out)]) == 2
    _one_line_error(capsys, "is in use by another reconbench run", f"pid {os.getpid()}")
    # a killed run's lock is stale: taken over with a warning
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / ".reconbench-run.lock").write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname()}))
    with RunLock(out):
        pass
    assert f"removing the stale lock {out / '.reconbench-run.lock'}" in capsys.readouterr().err
