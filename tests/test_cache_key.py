"""The cache key of a row moves with its own method's code and config, and only with those."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
METHODS = ["gt-tsdf", "planesweep-tsdf", "colmap", "vf-stage1-tsdf", "volumefusion", "atlas"]
# every package of the checkout (a folder with an __init__.py), whatever packages it grows
PACKAGES = tuple(sorted(p.name for p in REPO.iterdir() if (p / "__init__.py").is_file()))

KEYS = """
import json
from bench.cache_key import method_key
from methods.base import load_method
print(json.dumps({n: method_key(load_method(n)) for n in %r}))
""" % METHODS


def method_keys(root: Path) -> dict:
    """method_key of every built-in method, computed from the sources under `root`."""
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", KEYS], cwd=root, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def copy_sources(dst: Path) -> None:
    """The project's packages (their .py and YAML files; the shipped checkpoints linked),
    and the checkout's own package metadata where it has one (its entry points)."""
    for pkg in PACKAGES:
        shutil.copytree(REPO / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__", "checkpoints"))
    (dst / "methods" / "checkpoints").symlink_to(REPO / "methods" / "checkpoints")
    if (REPO / "reconbench.egg-info").is_dir():
        shutil.copytree(REPO / "reconbench.egg-info", dst / "reconbench.egg-info")


def test_editing_a_field_default_of_vf_stage1_tsdf_moves_its_key_only(tmp_path):
    copy_sources(tmp_path)
    before = method_keys(tmp_path)
    src = tmp_path / "methods" / "volumefusion" / "stage1_tsdf.py"
    text = src.read_text()
    old = "return FusionConfig(depth_max=5.0, bounds_margin=0.25, min_weight=1.5)"
    assert text.count(old) == 1, "vf-stage1-tsdf's fusion defaults moved: update this test"
    src.write_text(text.replace(old, "return FusionConfig(depth_max=5.0, bounds_margin=0.25, min_weight=2.5)"))
    after = method_keys(tmp_path)
    moved = sorted(n for n in METHODS if after[n] != before[n])
    assert moved == ["vf-stage1-tsdf"]
    assert after["vf-stage1-tsdf"]["code"] != before["vf-stage1-tsdf"]["code"]
    assert after["vf-stage1-tsdf"]["config_hash"] != before["vf-stage1-tsdf"]["config_hash"]


def test_code_files_follow_imports_not_whole_subpackages():
    from bench.cache_key import method_code_files
    from methods.base import load_method

    rel = {n: {str(f.relative_to(REPO)) for f in method_code_files(load_method(n))} for n in
           ("vf-stage1-tsdf", "volumefusion", "atlas")}
    assert "methods/volumefusion/stage1_tsdf.py" in rel["vf-stage1-tsdf"]
    assert "methods/volumefusion/stage1_tsdf.py" not in rel["volumefusion"] | rel["atlas"]
    assert "methods/volumefusion/volumefusion.py" not in rel["vf-stage1-tsdf"] | rel["atlas"]
    assert "methods/volumefusion/stage1.py" in rel["vf-stage1-tsdf"] & rel["volumefusion"]  # shared code is in both
    assert "methods/volumetric/__init__.py" in rel["atlas"]  # a package its imports run
    assert "methods/volumetric/tsdf_head.py" in rel["atlas"] & rel["volumefusion"]  # the toolkit both use
    assert not any(f.startswith("methods/volumefusion/") for f in rel["atlas"])  # Atlas runs none of VolumeFusion


def test_the_pipeline_code_is_the_runner_and_what_it_imports():
    from bench.cache_key import pipeline_code_files

    rel = {str(f.relative_to(REPO)) for f in pipeline_code_files()}
    # the runner itself, the scoring it imports (also inside functions), the row and the readers
    assert {"bench/runner.py", "bench/evaluate.py", "bench/gt.py", "store/shared_depth.py", "metrics/depth.py",
            "metrics/aggregate.py", "geometry/fusion.py", "geometry/render.py", "bench/datasets/base.py"} <= rel
    # a method's own code is the method's part of the key; tests and scripts are no part of a row
    assert not {"methods/gt_tsdf.py", "methods/atlas.py"} & rel
    assert not any(p.startswith(("tests/", "scripts/")) for p in rel)


def _edit(path: Path, line: str) -> None:
    path.write_text(path.read_text() + line)


def test_a_change_to_the_runners_scoring_path_moves_the_pipeline_key_and_nothing_else_does(tmp_path):
    from bench.cache_key import pipeline_code_version

    copy_sources(tmp_path)
    before = pipeline_code_version(tmp_path)
    assert before == pipeline_code_version(REPO)  # the same sources, wherever they lie
    _edit(tmp_path / "methods" / "gt_tsdf.py", "\nUNUSED = 1\n")  # a method's code: its own key
    assert pipeline_code_version(tmp_path) == before
    for scoring_file in ("bench/runner.py", "metrics/aggregate.py"):
        _edit(tmp_path / scoring_file, "\nUNUSED = 1\n")
        after = pipeline_code_version(tmp_path)
        assert after != before, scoring_file
        before = after
    # a module the runner starts to import joins the key: read from the imports, not a list
    (tmp_path / "bench" / "new_scoring_step.py").write_text("STEP = 1\n")
    assert pipeline_code_version(tmp_path) == before
    _edit(tmp_path / "bench" / "runner.py", "\nfrom bench.new_scoring_step import STEP  # noqa: E402\n")
    joined = pipeline_code_version(tmp_path)
    _edit(tmp_path / "bench" / "new_scoring_step.py", "STEP = 2\n")
    assert pipeline_code_version(tmp_path) not in (before, joined)
