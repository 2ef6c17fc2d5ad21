"""The shipped volumefusion/paper.yaml is the contract with the paper: every value the
paper gives is held here with the section that gives it (docs/paper-readings.md has the
readings), and each equals the dataclass default it restates (the defaults are the paper's
settings: paper.yaml overrides nothing). Every field of the stages is declared `paper(...)` or
`ours(...)` where it is defined (methods/volumefusion/config.py, methods/volumetric/config.py)."""
import re
from dataclasses import asdict, fields

import yaml

from methods.config import field_label, load_config, shipped_configs
from methods.volumefusion.config import Stage1Config, Stage2Config, VolumeFusionConfig

PAPER_YAML = shipped_configs() / "volumefusion" / "paper.yaml"

# field: (the paper's value, where the paper gives it); "supplement C" is its implementation
# and training scheme, "supplement D" the discrete kernel rotation
PAPER = {
    "stage1.image_height": (480, "Sec. 4.1"),  # "480(H) x 640(W)"
    "stage1.image_width": (640, "Sec. 4.1"),
    "stage1.feature_stride": (4, "Sec. 4.1"),  # depth and mask at 120 x 160
    "stage1.feature_channels": (32, "supplement C"),  # "96(3C)", "32(C)"
    "stage1.depth_planes": (48, "Sec. 3.1"),  # "D=48"
    "stage1.z_min": (0.5, "Sec. 3.1"),  # "z_min=0.5 meter"
    "stage1.neighbours": ((-1, 1), "Sec. 3.1"),  # I_(n-1), I_n, I_(n+1)
    "stage1.alpha_depth": (1.0, "Sec. 3.4"),  # "alpha, beta, and gamma are 1.0, 0.5, and 2.0"
    "stage1.beta_mask": (0.5, "Sec. 3.4"),
    "stage2.voxel_size": (0.04, "Sec. 4.1"),  # "0.04m per voxel"
    "stage2.train_volume": ((160, 160, 48), "supplement C"),  # 160(Vx) x 160(Vy) x 48(Vz)
    "stage2.test_volume": ((416, 416, 128), "Sec. 4.1"),  # 416 x 128 x 416, y up, in z-up order
    "stage2.views_per_volume": (15, "supplement C"),  # "15 reference views and 30 neighbor views"
    "stage2.rotation": ("discrete", "Sec. 3.3"),  # Discrete Kernel Rotation, D_R
    "stage2.use_depth": (True, "Sec. 3.2"),  # V^U has C + 1 channels
    "stage2.use_mask": (True, "Sec. 3.2"),  # the masked depth maps Z^ are embedded
    "stage2.depth_splat": ("hard", "Sec. 3.2"),  # "incremented by 1", then averaged
    "stage2.gamma_tsdf": (2.0, "Sec. 3.4"),
    "stage2.frames_stride": (1, "supplement C"),  # "We use all images for test"
    "train.epochs": (100, "Sec. 4.1"),
    "train.lr": (1e-4, "Sec. 4.1"),  # "initial learning rate as 0.0001"
    "train.lr_halve_at": (0.5, "Sec. 4.1"),  # "drop the learning rate by half after 50 epochs"
    "train.batch_size": (1, "supplement C"),  # "The size of the batch per GPU is set as 1"
}


def yaml_labels() -> dict[str, str]:
    """{'section.field': its comment ('' when none)} over paper.yaml's fields."""
    out, section = {}, None
    for line in PAPER_YAML.read_text().splitlines():
        top = re.match(r"^(\w+):\s*(#.*)?$", line)
        if top:
            section = top.group(1)
            continue
        leaf = re.match(r"^  (\w+):[^#]*(?:#\s*(.*))?$", line)
        if leaf:
            out[f"{section}.{leaf.group(1)}"] = leaf.group(2) or ""
    return out


def dataclass_labels(cls) -> dict[str, str]:
    """{field: 'paper: <where>' / 'ours: <why>' ('' when unlabelled)}, as each field of a
    config dataclass, and of the config parts it is made of (methods.volumetric.config),
    declares it (`methods.config.paper` / `ours`)."""
    labels = {f.name: field_label(f) for f in fields(cls)}
    return {name: f"{label[0]}: {label[1]}" if label else "" for name, label in labels.items()}


def test_paper_yaml_sets_every_value_the_paper_gives_and_nothing_else():
    cfg = load_config(VolumeFusionConfig, "volumefusion/paper.yaml")
    for key, (value, where) in PAPER.items():
        section, name = key.split(".")
        assert getattr(getattr(cfg, section), name) == value, f"{key}: paper {value} ({where})"
    labels = yaml_labels()
    # exactly the values the paper gives, each labelled "paper" with the section that gives it
    assert set(labels) == set(PAPER)
    for key, (_, where) in PAPER.items():
        assert labels[key].startswith("paper: ") and where in labels[key], f"{key}: its label should cite {where}: {labels[key]!r}"


def test_every_stage_field_is_labelled_paper_or_ours_where_it_is_defined():
    for section, cls in (("stage1", Stage1Config), ("stage2", Stage2Config)):
        labels = dataclass_labels(cls)
        assert set(labels) == {f.name for f in fields(cls)}
        unlabelled = [k for k, c in labels.items() if not c.startswith(("paper: ", "ours: "))]
        assert not unlabelled, f"{cls.__name__} fields without a 'paper: ' / 'ours: ' label: {unlabelled}"
        paper = {f"{section}.{k}" for k, c in labels.items() if c.startswith("paper")}
        assert paper == {k for k in PAPER if k.startswith(section + ".")}


def test_the_dataclass_defaults_are_paper_yaml():
    # one source of truth: a default that disagreed (y-up volume sizes on a z-up grid) fails here
    assert asdict(VolumeFusionConfig()) == asdict(load_config(VolumeFusionConfig, "volumefusion/paper.yaml"))
    defaults = asdict(VolumeFusionConfig())
    for section, values in yaml.safe_load(PAPER_YAML.read_text()).items():
        for name, value in values.items():  # each value paper.yaml states is the default it restates
            default = defaults[section][name]
            assert (list(default) if isinstance(default, tuple) else default) == value, f"{section}.{name}"
    assert VolumeFusionConfig().stage2.train_volume == (160, 160, 48)
    assert VolumeFusionConfig().stage2.test_volume == (416, 416, 128)
