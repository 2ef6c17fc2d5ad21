"""The Atlas-style single stage: features averaged over views, 3D CNN, L_TSDF only."""
from dataclasses import asdict, fields

import numpy as np
import pytest
import torch

from methods.atlas import AtlasConfig, AtlasNet
from methods.config import load_config
from methods.volumetric.grid import VoxelGrid

torch.set_num_threads(1)
TINY = ["image.image_height=48", "image.image_width=64", "volume.hourglass_stacks=1", "volume.voxel_size=0.16",
        "volume.test_volume=[40,20,40]", "volume.chunk_voxels=24", "volume.chunk_overlap=4", "volume.depth_max=3.0"]


def test_feature_volume_is_the_mean_over_the_views_that_see_each_voxel():
    cfg = load_config(AtlasConfig, "volumefusion/cpu.yaml", TINY)
    net = AtlasNet(cfg).double()
    K = torch.tensor([[8.0, 0, 7.5], [0, 8.0, 5.5], [0, 0, 1]], dtype=torch.float64).expand(2, 3, 3)
    T = torch.eye(4, dtype=torch.float64).expand(2, 4, 4).clone()
    T[1, 0, 3] = 1.0  # second camera 1 m to the right: the frusta overlap in part
    feats = torch.ones(2, 3, 12, 16, dtype=torch.float64)
    feats[1] *= 3.0
    grid = VoxelGrid((-2.0, -0.5, 0.5), 0.1, (40, 10, 10))
    vol, count = net.volume(feats, K, T, grid)
    one = torch.tensor(1.0, dtype=torch.float64)
    both = count == 2
    first = (count == 1) & torch.isclose(vol[0], one)
    second = (count == 1) & torch.isclose(vol[0], 3 * one)
    assert both.any() and first.any() and second.any()
    assert torch.allclose(vol[:, both], torch.full_like(vol[:, both], 2.0))  # (1 + 3) / 2
    assert torch.all(vol[:, count == 0] == 0)
    assert torch.all(first | second | both | (count == 0))


def test_atlas_trains_with_the_tsdf_loss_only_and_reaches_its_features():
    from bench.training.atlas_task import AtlasTask
    from bench.training.volume_data import VolumeDataset
    from bench.synthetic import make_scene
    from torch.utils.data import default_collate

    cfg = load_config(AtlasConfig, "volumefusion/cpu.yaml", TINY + ["volume.train_volume=[16,16,16]", "volume.views_per_volume=3"])
    scene = make_scene(seed=0, n_frames=6, hw=(48, 64))
    batch = default_collate([VolumeDataset([scene], cfg, samples_per_scene=1)[0]])
    task = AtlasTask()
    model = task.build_model(cfg)
    loss, parts = task.compute_loss(model, batch, cfg)
    assert set(parts) == {"loss_tsdf"}
    assert loss.item() == pytest.approx(cfg.volume.gamma_tsdf * parts["loss_tsdf"])
    loss.backward()
    g = model.features.out.weight.grad
    assert g is not None and g.abs().sum() > 0


def test_atlas_method_reconstructs_a_scene_from_a_checkpoint(tmp_path):
    from bench.synthetic import make_scene
    from methods.base import load_method
    from methods.checkpoint import save_checkpoint

    cfg = load_config(AtlasConfig, "volumefusion/cpu.yaml", TINY)
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "atlas.pt", task="atlas", config=asdict(cfg), model=AtlasNet(cfg).state_dict())
    scene = make_scene(seed=3, n_frames=4, hw=(48, 64))
    rec = load_method("atlas", checkpoint=str(path)).reconstruct(scene)
    assert rec.tsdf is not None and not rec.depths and rec.depth_from == "mesh"
    assert np.all(np.abs(rec.tsdf.tsdf) <= 1)
    with pytest.raises(ValueError, match="variants"):
        load_method("atlas:big", checkpoint=str(path))


# the same tiny sizes in VolumeFusion's layout, which Atlas's config had until it held only what it reads
OLD_TINY = [t.replace("image.", "stage1.").replace("volume.", "stage2.") for t in TINY]


def test_atlas_config_holds_only_what_atlas_reads_and_volumefusions_fields_do_not_reach_it():
    from methods.volumefusion.config import VolumeFusionConfig

    assert [f.name for f in fields(AtlasConfig)] == ["image", "volume", "train"]
    plain = asdict(load_config(AtlasConfig, "volumefusion/cpu.yaml", TINY))
    # stereo, PosedConv and depth-embedding settings of a VolumeFusion config are dropped on the way in
    vf = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml",
                     OLD_TINY + ["stage1.depth_planes=32", "stage1.z_min=0.3", "stage2.rotation=none", "stage2.use_depth=false"])
    assert asdict(load_config(AtlasConfig, asdict(vf))) == plain
    assert asdict(load_config(AtlasConfig, vf)) == plain
    # what Atlas reads comes across, field by field, from the sections that held it
    assert asdict(load_config(AtlasConfig, "volumefusion/cpu.yaml", OLD_TINY)) == plain
    assert load_config(AtlasConfig, "volumefusion/cpu.yaml", ["stage2.chunk_overlap=4"]).volume.chunk_overlap == 4
    with pytest.raises(ValueError, match="unknown field"):
        load_config(AtlasConfig, None, ["volume.rotation=none"])


def test_an_atlas_checkpoint_saved_in_volumefusions_layout_gives_the_tsdf_of_one_in_atlas_own(tmp_path):
    from bench.synthetic import make_scene
    from methods.base import load_method
    from methods.checkpoint import CheckpointError, save_checkpoint
    from methods.volumefusion.config import VolumeFusionConfig

    old_cfg = asdict(load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", OLD_TINY))
    cfg = load_config(AtlasConfig, "volumefusion/cpu.yaml", TINY)
    torch.manual_seed(0)
    state = AtlasNet(cfg).state_dict()
    old = save_checkpoint(tmp_path / "old.pt", task="atlas", config=old_cfg, model=state)
    new = save_checkpoint(tmp_path / "new.pt", task="atlas", config=asdict(cfg), model=state)
    scene = make_scene(seed=3, n_frames=4, hw=(48, 64))
    a, b = (load_method("atlas", checkpoint=str(p), precision="fp32") for p in (old, new))
    assert a.config == b.config == cfg
    ta, tb = (m.reconstruct(scene).tsdf for m in (a, b))
    np.testing.assert_array_equal(ta.tsdf, tb.tsdf)
    np.testing.assert_array_equal(ta.weight, tb.weight)
    # the architecture check reads the old layout too, and names Atlas's own fields
    with pytest.raises(CheckpointError, match=r"image\.feature_channels: checkpoint 8, config 16"):
        load_method("atlas", checkpoint=str(old), overrides=["image.feature_channels=16"])


def test_the_shipped_atlas_checkpoint_loads_with_the_config_saved_beside_it():
    import yaml

    from methods.atlas import Atlas
    from methods.base import load_method

    path = Atlas.default_checkpoint()
    beside = yaml.safe_load(path.with_name("atlas_cpu_config.yaml").read_text())
    assert "stage1" in beside and "image" not in beside  # saved in VolumeFusion's layout
    method = load_method("atlas")
    assert method.config == load_config(AtlasConfig, beside)
    assert method.config.image.feature_channels == beside["stage1"]["feature_channels"]
    assert method.config.volume.norm == beside["stage2"]["norm"] != method.config.image.norm
    method.build()  # every tensor fits
