"""One config path for every method: config_cls < default YAML (or --config) < variant <
--set, the shipped YAML files as package data holding only what differs from the
defaults, and `reconbench run --set NAME.field=value` / `--config NAME=path`."""
import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bench.commands.run import method_settings, parse_method_configs, select_methods
from methods.base import available_methods, load_method
from methods.config import ConfigError, load_config, shipped_config_names, shipped_configs
from methods.volumefusion.config import VolumeFusionConfig

REPO = Path(__file__).resolve().parents[1]

# per method: a field a `--set` changes (dotted, as on the command line) and its new value
SETTINGS = {
    "gt-tsdf": ("fusion.voxel_size", 0.08),
    "planesweep-tsdf": ("stereo.num_planes", 32),
    "colmap": ("max_num_features", 1024),
    "vf-stage1-tsdf": ("fusion.voxel_size", 0.08),
    "volumefusion": ("stage2.chunk_voxels", 40),
    "volumefusion:conv3d": ("stage2.chunk_voxels", 40),
    "atlas": ("volume.chunk_overlap", 4),
}


def field(cfg, dotted: str):
    for part in dotted.split("."):
        cfg = getattr(cfg, part)
    return cfg


def registered() -> set[str]:
    return {name for name, cls in available_methods().items() if not isinstance(cls, Exception)}


def test_every_registered_method_has_a_typed_config_and_every_one_is_in_this_test():
    for name, cls in available_methods().items():
        assert not isinstance(cls, Exception), f"{name}: {cls}"
        assert dataclasses.is_dataclass(cls.config_cls), f"{name} has no config_cls"
        assert cls.default_config is None or cls.default_config in shipped_config_names()
    assert {n.partition(":")[0] for n in SETTINGS} == set(available_methods())


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_run_set_changes_that_methods_config_and_its_config_hash(name):
    key, value = SETTINGS[name]
    plain = load_method(name)
    assert field(plain.config, key) != value
    configs, sets = parse_method_configs([], [f"{name}.{key}={value}"], [name], registered())
    [method], skipped, failed = select_methods([name], "cpu", {}, "fp32", configs, sets)
    assert not skipped and not failed
    assert field(method.config, key) == value
    assert method.config_hash() != plain.config_hash()
    # nothing else moved
    rest = dataclasses.asdict(method.config)
    d = rest
    parts = key.split(".")
    for p in parts[:-1]:
        d = d[p]
    d[parts[-1]] = field(plain.config, key)
    assert rest == dataclasses.asdict(plain.config)


def test_a_set_for_the_base_name_reaches_every_variant_and_a_variants_own_comes_after():
    names = ["volumefusion", "volumefusion:conv3d"]
    configs, sets = parse_method_configs(
        [], ["volumefusion.stage2.chunk_voxels=40", "volumefusion:conv3d.stage2.chunk_voxels=48"], names, registered())
    assert method_settings("volumefusion", configs, sets)["overrides"] == ["stage2.chunk_voxels=40"]
    assert method_settings("volumefusion:conv3d", configs, sets)["overrides"] == [
        "stage2.chunk_voxels=40", "stage2.chunk_voxels=48"]
    methods, _, failed = select_methods(names, "cpu", {}, "fp32", configs, sets)
    assert not failed
    assert [m.config.stage2.chunk_voxels for m in methods] == [40, 48]
    assert methods[1].config.stage2.rotation == "none"  # the variant still holds


def test_run_config_method_path_replaces_the_default_yaml(tmp_path):
    cfg = tmp_path / "ps.yaml"
    cfg.write_text("fusion:\n  voxel_size: 0.06\nstereo:\n  window: 5\n")
    configs, sets = parse_method_configs([f"planesweep-tsdf={cfg}"], ["planesweep-tsdf.fusion.min_weight=2.0"],
                                         ["planesweep-tsdf", "gt-tsdf"], registered())
    methods, _, failed = select_methods(["planesweep-tsdf", "gt-tsdf"], "cpu", {}, "fp32", configs, sets)
    assert not failed
    ps, gt = methods
    assert (ps.config.fusion.voxel_size, ps.config.stereo.window, ps.config.fusion.min_weight) == (0.06, 5, 2.0)
    assert gt.config == load_method("gt-tsdf").config  # the other method is untouched
    # a shipped config by name: volumefusion on paper.yaml keeps the checkpoint's architecture check
    configs, _ = parse_method_configs(["volumefusion=volumefusion/paper.yaml"], [], ["volumefusion"], registered())
    _, skipped, failed = select_methods(["volumefusion"], "cpu", {}, "fp32", configs, {})
    assert failed and "does not fit the config" in skipped[0]


def test_run_refuses_settings_it_cannot_apply():
    reg = registered()
    with pytest.raises(ValueError, match="METHOD.KEY=VALUE"):
        parse_method_configs([], ["voxel_size=0.08"], None, reg)
    with pytest.raises(ValueError, match="not a registered method"):
        parse_method_configs([], ["nosuch.voxel_size=0.08"], None, reg)
    with pytest.raises(ValueError, match="does not run"):
        parse_method_configs([], ["gt-tsdf.voxel_size=0.08"], ["planesweep-tsdf"], reg)
    with pytest.raises(ValueError, match="does not run"):  # no --methods: variants do not run
        parse_method_configs([], ["volumefusion:conv3d.stage2.chunk_voxels=64"], None, reg)
    with pytest.raises(ValueError, match="METHOD=PATH"):
        parse_method_configs(["planesweep-tsdf"], [], None, reg)
    _, skipped, failed = select_methods(["gt-tsdf"], "cpu", {}, "fp32", {}, {"gt-tsdf": ["voxel_sise=0.08"]})
    assert failed and "unknown field(s) ['voxel_sise']" in skipped[0]


def test_the_variant_check_is_the_base_classes():
    with pytest.raises(ValueError, match="planesweep-tsdf has no variants"):
        load_method("planesweep-tsdf:fast")
    with pytest.raises(ValueError, match="volumefusion: unknown variant 'spin'; known: conv3d, rot-interp"):
        load_method("volumefusion:spin")


def test_the_shipped_yaml_files_hold_only_what_differs_from_the_defaults():
    # paper.yaml is the exception by design: it restates the paper's values (test_paper_config)
    from bench.synthetic.config import SyntheticConfig

    classes = {"volumefusion/cpu.yaml": VolumeFusionConfig, "synthetic/quick.yaml": SyntheticConfig,
               "synthetic/scannet-sizes.yaml": SyntheticConfig, "synthetic/wide.yaml": SyntheticConfig}
    # recipes (recipes/*.yaml) hold stages, not one config: tests/test_recipes.py
    assert {n for n in shipped_config_names() if not n.startswith("recipes/")} == set(classes) | {"volumefusion/paper.yaml"}

    def leaves(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from leaves(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}", v

    for name, cls in classes.items():
        defaults = dict(leaves(dataclasses.asdict(cls())))
        restated = [k for k, v in leaves(yaml.safe_load(shipped_configs().joinpath(name).read_text()))
                    if k in defaults  # a key inside a mapping field (depth_models.tof) is no default's
                    and (list(defaults[k]) if isinstance(defaults[k], tuple) else defaults[k]) == v]
        assert not restated, f"{name} restates defaults: {restated}"


def test_the_cpu_config_is_the_small_one_the_docs_describe():
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml")
    assert (cfg.stage1.image_height, cfg.stage1.image_width, cfg.stage1.feature_channels) == (192, 256, 8)
    assert (cfg.stage1.depth_planes, cfg.stage1.hourglass_stacks) == (48, 2)
    assert (cfg.stage2.voxel_size, cfg.stage2.train_volume, cfg.stage2.norm) == (0.08, (48, 48, 40), "batch")
    with pytest.raises(ConfigError, match="config file not found: volumefusion/gpu.yaml.*volumefusion/cpu.yaml"):
        load_config(VolumeFusionConfig, "volumefusion/gpu.yaml")


def test_the_package_data_a_wheel_gets_holds_every_shipped_config_and_loads_without_the_clone(tmp_path):
    # build_py is the step of `pip wheel` that lays out the packages and their package data
    # (no network, no wheel package needed); the copy is then imported on its own
    build = tmp_path / "lib"
    subprocess.run([sys.executable, "-c", "from setuptools import setup; setup()", "-q", "build_py",
                    "--build-lib", str(build)], cwd=REPO, check=True, capture_output=True, timeout=120)
    names = shipped_config_names()
    for name in names:
        assert (build / "methods" / "configs" / name).is_file(), name
    script = (
        "import methods.config as c, sys\n"
        f"assert c.__file__.startswith({str(build)!r}), c.__file__\n"
        "from methods.volumefusion.config import VolumeFusionConfig\n"
        "from bench.synthetic.config import SyntheticConfig\n"
        "print(sorted(c.shipped_config_names()))\n"
        "from bench.training.recipes import load_recipe\n"
        "for n in c.shipped_config_names():\n"
        "    if n.startswith('recipes/'):\n"
        "        load_recipe(n)\n"
        "    else:\n"
        "        c.load_config(VolumeFusionConfig if n.startswith('volumefusion/') else SyntheticConfig, n)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(build), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(sorted(names))


def test_the_run_command_line_carries_set_and_config_to_the_methods(tmp_path):
    from bench.cli import build_parser

    args = build_parser().parse_args([
        "run", "--methods", "planesweep-tsdf,volumefusion:conv3d", "--set", "planesweep-tsdf.stereo.num_planes=32",
        "volumefusion:conv3d.stage2.chunk_voxels=40", "--set", "planesweep-tsdf.fusion.voxel_size=0.08",
        "--config", "planesweep-tsdf=my.yaml", "--out", str(tmp_path)])
    assert args.overrides == ["planesweep-tsdf.stereo.num_planes=32", "volumefusion:conv3d.stage2.chunk_voxels=40",
                              "planesweep-tsdf.fusion.voxel_size=0.08"]
    configs, sets = parse_method_configs(args.configs, args.overrides, args.methods.split(","), registered())
    assert configs == {"planesweep-tsdf": "my.yaml"}
    assert sets == {"planesweep-tsdf": ["stereo.num_planes=32", "fusion.voxel_size=0.08"],
                    "volumefusion:conv3d": ["stage2.chunk_voxels=40"]}
    # a bad one is refused by `reconbench run` before any work, in one line
    from bench.cli import main

    assert main(["run", "--methods", "gt-tsdf", "--set", "gt-tsdf.fusion.voxel_sise=0.08", "--out", str(tmp_path / "o")]) != 0
    assert main(["run", "--methods", "gt-tsdf", "--set", "planesweep-tsdf.fusion.voxel_size=0.08",
                 "--out", str(tmp_path / "o")]) != 0
