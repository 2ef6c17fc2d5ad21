"""Stage-2 training samples: the GT TSDF they crop is the one the evaluation scores against
(Atlas's fusion of the GT depth), and each holds views_per_volume references (15 in the
paper, supplement C) with their neighbours."""
import numpy as np
import pytest
import torch

from bench.gt import GTConfig, prepare_scene
from bench.training.volume_data import VolumeDataset
from methods.config import load_config
from methods.volumefusion.config import VolumeFusionConfig

TINY = ["stage1.image_height=32", "stage1.image_width=48", "stage2.train_volume=[16,16,16]"]


@pytest.fixture(scope="module")
def scene():
    from bench.synthetic import make_scene

    return make_scene(seed=0, n_frames=12, hw=(48, 64))


def test_training_target_is_the_gt_tsdf_the_evaluation_scores_against(scene, tmp_path):
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY)
    trained = VolumeDataset([scene], cfg, samples_per_scene=1).gt[0]
    scored = prepare_scene(scene, tmp_path, GTConfig())[cfg.stage2.voxel_size]
    # one maker (bench.gt.fuse_gt_tsdf), one depth limit: Atlas's 3 m (stage2.depth_max is 5 m)
    assert GTConfig().fusion.depth_max == 3.0 and cfg.stage2.depth_max != GTConfig().fusion.depth_max
    np.testing.assert_array_equal(trained.origin, scored.origin)
    np.testing.assert_array_equal(trained.tsdf, scored.tsdf)
    np.testing.assert_array_equal(trained.weight, scored.weight)


@pytest.mark.parametrize("views", [2, 3])
def test_a_training_sample_holds_views_per_volume_references_each_with_its_neighbours(scene, views):
    torch.set_num_threads(1)
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY + [f"stage2.views_per_volume={views}"])
    sample = VolumeDataset([scene], cfg, samples_per_scene=1)[0]
    assert sample["images"].shape[:2] == (views, 3)  # reference, n-1, n+1
    assert sample["cam_to_world"].shape[:2] == (views, 3) and sample["gt_depth"].shape[0] == views


def test_atlas_samples_are_volumefusions_references_alone(scene):
    from methods.atlas import AtlasConfig

    torch.set_num_threads(1)
    vf = VolumeDataset([scene], load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", TINY), samples_per_scene=2)
    # the same settings read in Atlas's own layout (image, volume): the same crops, the same references
    atlas = VolumeDataset([scene], load_config(AtlasConfig, "volumefusion/cpu.yaml", TINY), samples_per_scene=2)
    for i in range(2):
        a, v = atlas[i], vf[i]
        assert a["images"].shape[1] == 1 and v["images"].shape[1] == 3  # Atlas reads no neighbour
        for key in ("gt_tsdf", "grid_origin", "refs", "gt_depth", "K"):
            assert torch.equal(a[key], v[key]), key
        assert torch.equal(a["images"][:, 0], v["images"][:, 0])
        assert torch.equal(a["cam_to_world"][:, 0], v["cam_to_world"][:, 0])
