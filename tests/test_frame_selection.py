"""Key frames as the protocol and stereo neighbours by pose, on a sequence with uneven
spacing: the operator pauses (0.5 mm between frames), then sweeps fast (5 cm a frame)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bench.cache_key import scene_fingerprint
from bench.datasets import DatasetError, default_key_frames, parse_key_frames
from bench.datasets.base import Dataset, SceneFiles, split_frame_range
from geometry.frame_selection import NeighbourRule, frustum_overlap, pose_neighbours, select_key_frames
from geometry.types import Frame
from methods.volumefusion.config import Stage1Config
from methods.volumefusion.stage1 import scene_neighbours
from methods.volumefusion.stage1_tsdf import predict_stage1

K = np.array([[100.0, 0, 64], [0, 100.0, 48], [0, 0, 1]])
HW = (96, 128)
PAUSE, SWEEP, PAUSE_STEP, SWEEP_STEP = 10, 20, 0.0005, 0.05


def uneven_poses() -> np.ndarray:
    """30 cameras looking along +z, sliding along x: 10 in a pause, then 20 in a fast sweep."""
    x = np.concatenate([np.arange(PAUSE) * PAUSE_STEP, (PAUSE - 1) * PAUSE_STEP + np.arange(1, SWEEP + 1) * SWEEP_STEP])
    poses = np.tile(np.eye(4), (len(x), 1, 1))
    poses[:, 0, 3] = x
    return poses


class MemoryDataset(Dataset):
    """The uneven sequence as a dataset (no files): the base class's frame selection."""

    reader = "MemoryDataset"
    default_name = "memory"

    def __init__(self, **kw):
        super().__init__("/nowhere", **kw)

    def _find_scenes(self, root: Path) -> tuple[dict[str, Path], str]:
        return {"room": root}, str(root)

    def _read_scene(self, scene_id: str) -> SceneFiles:
        poses = uneven_poses()
        ids = [f"{i:03d}" for i in range(len(poses))]

        def load(fid: str) -> Frame:
            return Frame(fid, np.zeros((*HW, 3), np.uint8), np.full(HW, 2.0, np.float32), K, K, poses[int(fid)])

        return SceneFiles(ids, poses, load, HW, HW, K, K)


def test_key_frames_skip_the_pause_and_keep_every_tenth_of_a_metre_of_the_sweep():
    # frame 0, then the first frame >= 0.1 m from the last key: 11 (x = 0.1045), 13, ..., 29
    assert select_key_frames(uneven_poses(), 0.1, 15.0) == [0, *range(11, 30, 2)]


def test_the_dataset_keeps_key_frames_and_fuses_its_reference_from_every_frame():
    ds = MemoryDataset()
    ds.key_frames = (0.1, 15.0)
    scene = ds.load_scene("room")
    assert scene.frame_ids == [f"{i:03d}" for i in [0, *range(11, 30, 2)]]
    assert len(scene.reference) == 30 and scene.meta["key_frames"] == "key frames 0.1 m / 15 deg"
    # the rule is part of what identifies the frames a row was made from
    every = MemoryDataset().load_scene("room")
    assert every.reference is None and len(every) == 30 and every.meta["key_frames"] == "all frames"
    assert scene_fingerprint(ds, scene)["key_frames"] != scene_fingerprint(ds, every)["key_frames"]
    # max_frames counts key frames; the reference then ends at the last one kept
    capped = MemoryDataset(max_frames=3)
    capped.key_frames = (0.1, 15.0)
    s = capped.load_scene("room")
    assert s.frame_ids == ["000", "011", "013"] and s.reference.frame_ids == [f"{i:03d}" for i in range(14)]
    # the stride comes first: every 2nd frame (0, 2, ..., 28), then the rule
    strided = MemoryDataset(stride=2)
    strided.key_frames = (0.1, 15.0)
    assert strided.load_scene("room").frame_ids == ["000", "012", "014", "016", "018", "020", "022", "024", "026", "028"]


def test_key_frame_option_parses_metres_degrees_or_all_and_real_datasets_default_to_the_scannet_rule():
    assert parse_key_frames("0.1,15") == (0.1, 15.0) and parse_key_frames("all") is None
    for bad in ("0.1", "a,b", "-1,5", "0,0", "0.1,15,3"):
        with pytest.raises(DatasetError, match="--key-frames"):
            parse_key_frames(bad)
    assert default_key_frames("7scenes") == (0.1, 15.0) and default_key_frames("scannet") == (0.1, 15.0)
    assert default_key_frames("synthetic") is None  # its generator already keeps key frames only


def test_neighbours_by_pose_leave_the_pause_for_the_trained_baseline():
    poses = uneven_poses()
    rule = NeighbourRule()
    # a reference in the pause: its index neighbours 4 and 6 are 0.5 mm away (no parallax);
    # by pose it gets the sweep frames nearest 0.1 m: 11 (0.102 m) and 12 (0.152 m)
    nb = pose_neighbours(poses, 5, 2, rule, K, HW)
    assert sorted(nb) == [11, 12]
    base = np.linalg.norm(poses[nb, :3, 3] - poses[5, :3, 3], axis=1)
    assert ((base > 0.05) & (base < 0.2)).all()
    # in the sweep, frames n-2 and n+2 (0.1 m) rather than n-1 and n+1 (0.05 m)
    assert sorted(pose_neighbours(poses, 20, 2, rule, K, HW)) == [18, 22]
    # Stage 1's neighbours, in frame order as the network was trained (n-1 before n+1)
    nbrs = scene_neighbours(poses, K, HW, Stage1Config(image_height=HW[0], image_width=HW[1]))
    assert nbrs[5] == [11, 12] and nbrs[20] == [18, 22]
    assert scene_neighbours(poses, K, HW, Stage1Config(neighbour_selection="index"))[5] == [4, 6]


def test_a_neighbour_turned_away_is_not_chosen_and_a_degenerate_sequence_still_gets_two():
    poses = np.tile(np.eye(4), (4, 1, 1))
    poses[1:, 0, 3] = [0.1, -0.1, 0.1]
    turn = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)  # 90 degrees about y
    poses[3, :3, :3] = turn
    assert frustum_overlap(K, HW, poses[0], poses[3:])[0] == 0.0
    assert sorted(pose_neighbours(poses, 0, 2, NeighbourRule(), K, HW)) == [1, 2]
    still = np.tile(np.eye(4), (3, 1, 1))  # three frames at one spot: no baseline anywhere
    assert sorted(pose_neighbours(still, 0, 2, NeighbourRule(), K, HW)) == [1, 2]


class RecordingNet(torch.nn.Module):
    """Stands in for Stage1Net: records the ref_to_src baselines it is given."""

    def __init__(self):
        super().__init__()
        self.baselines = []

    def features(self, img):
        return img[..., ::4, ::4]

    def from_features(self, ref_feat, src_feat, K, ref_to_src, image_hw):
        self.baselines.append(torch.linalg.norm(ref_to_src[0, :, :3, 3], dim=-1).tolist())
        z = torch.ones(1, *ref_feat.shape[-2:])
        return {"masked_depth": z, "depth": z, "mask_prob": z, "K_feat": K / 4}


def test_stage1_inference_feeds_the_network_neighbours_chosen_by_pose():
    net = RecordingNet()
    scene = MemoryDataset().load_scene("room")
    cfg = Stage1Config(image_height=HW[0], image_width=HW[1])
    preds = predict_stage1(net, scene, cfg, "cpu")
    assert len(preds) == 30 and len(net.baselines) == 30
    # pause frames see the sweep at about the trained spacing; the sweep sees 0.1 m
    assert all(0.05 < b < 0.2 for n in range(PAUSE) for b in net.baselines[n])
    assert all(abs(b - 0.1) < 1e-6 for n in range(12, 28) for b in net.baselines[n])


def test_a_frame_range_selects_a_block_of_the_recording_before_the_stride():
    ds = MemoryDataset()
    ds.scene_names = ["room@10-20"]
    scene = ds.load_scene("room@10-20")
    assert scene.name == "room@10-20" and scene.frame_ids == [f"{i:03d}" for i in range(10, 20)]
    ds.stride = 3
    assert ds.load_scene("room@10-20").frame_ids == ["010", "013", "016", "019"]
    ds.scene_names = ["room@40-50"]
    with pytest.raises(DatasetError, match="has 30 frames, none in 40-50"):
        ds.load_scene("room@40-50")
    with pytest.raises(DatasetError, match="is empty"):
        split_frame_range("room@20-10")


def test_redkitchen_splits_hold_out_a_contiguous_block_of_real_frames(shared_dir):
    from bench.datasets import open_dataset

    root = shared_dir / "data" / "7scenes-redkitchen"
    val = open_dataset("7scenes", root, split="redkitchen-val").load_scene("redkitchen/seq-01@0-200")
    train = open_dataset("7scenes", root, split="redkitchen-train", key_frames=(0.1, 15.0))
    [name] = train.scene_names
    scene = train.load_scene(name)
    assert len(val) == 200 and val.frame_ids[0] == "000000" and val.frame_ids[-1] == "000199"
    ids = [int(f) for f in scene.frame_ids]
    assert min(ids) >= 250 and len(scene.reference) == 750  # no frame of (or next to) the held-out block


def test_pose_triplets_make_every_frame_a_reference_at_the_trained_baseline():
    from bench.training.data import TripletDataset

    scene = MemoryDataset().load_scene("room")
    cfg = Stage1Config(image_height=HW[0], image_width=HW[1])
    by_index = TripletDataset([scene], cfg)
    by_pose = TripletDataset([scene], cfg, neighbours="pose")
    assert len(by_index) == 28 and by_index.items[4] == (0, 5, [4, 6])  # frames 0 and 29 lack n-1 / n+1
    assert len(by_pose) == 30 and by_pose.items[5] == (0, 5, [11, 12]) and by_pose.items[20] == (0, 20, [18, 22])
    sample = by_pose[5]
    base = torch.linalg.norm(sample["ref_to_src"][:, :3, 3], dim=-1)
    assert ((base > 0.05) & (base < 0.2)).all()


def test_stage2_crops_give_each_reference_its_pose_neighbours_and_fuse_the_gt_from_every_frame():
    from bench.gt import GTConfig, fuse_gt_tsdf
    from bench.training.volume_data import VolumeDataset
    from geometry.upright import upright_scene
    from methods.config import load_config
    from methods.volumefusion.config import VolumeFusionConfig

    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml",
                      ["stage1.image_height=32", "stage1.image_width=48", "stage2.train_volume=[16,16,16]"])
    scene = MemoryDataset().load_scene("room")
    ds = VolumeDataset([scene], cfg, samples_per_scene=6)
    assert ds.neighbours[0][5] == [11, 12] and ds.neighbours[0][20] == [18, 22]  # as inference: not 4, 6
    refs_seen = []
    for sample in ds:  # every reference with the neighbours inference gives it
        refs = sample["refs"].tolist()
        refs_seen += refs
        for v, n in enumerate(refs):
            # the poses of the upright world the crops are cut in (these cameras look along +z:
            # gravity along +y, geometry.upright turns it)
            np.testing.assert_array_equal(sample["cam_to_world"][v, 1:].numpy(), ds.scenes[0].poses[ds.neighbours[0][n]])
    assert any(n < PAUSE for n in refs_seen)  # references in the pause among them
    # key frames: the crops' GT is fused from every frame of the span, as the evaluation's
    keyed = MemoryDataset()
    keyed.key_frames = (0.1, 15.0)
    key_scene = keyed.load_scene("room")
    gt = VolumeDataset([key_scene], cfg, samples_per_scene=1).gt[0]
    gt_cfg = GTConfig(voxel_sizes=(cfg.stage2.voxel_size,))
    upright = upright_scene(key_scene)[0]  # the world the crops are cut in; its reference turned with it
    every = fuse_gt_tsdf(upright.reference, gt_cfg)[cfg.stage2.voxel_size]
    keys_only = fuse_gt_tsdf(upright.subset(range(len(upright))), gt_cfg)[cfg.stage2.voxel_size]
    np.testing.assert_array_equal(gt.weight, every.weight)
    assert gt.weight.sum() > 2 * keys_only.weight.sum()  # 30 frames fused, not the 11 key frames


def test_at_a_wide_spacing_the_frames_beside_the_reference_fill_in_not_one_from_far_back():
    # key frames 0.7 m apart along x (past max_baseline_m: none passes the rule); frame 9 comes
    # back to 0.1 m of frame 5 but looks the other way: the nearest baseline, no overlap at all
    poses = np.tile(np.eye(4), (10, 1, 1))
    poses[:, 0, 3] = 0.7 * np.arange(10)
    poses[9, 0, 3] = 3.6
    poses[9, :3, :3] = np.diag([-1.0, 1.0, -1.0])  # turned 180 degrees about y
    assert frustum_overlap(K, HW, poses[5], poses[9:])[0] == 0.0
    assert sorted(pose_neighbours(poses, 5, 2, NeighbourRule(), K, HW)) == [4, 6]
