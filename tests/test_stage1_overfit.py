"""Stage 1 can learn: the cpu config overfits one tiny synthetic scene to AbsRel < 0.05.

The cpu config's network (C = 8, D = 32, 2 hourglass stacks) at 48 x 64 input (features
12 x 16) on one 6-frame room (4 reference-neighbour triplets), Adam at cpu.yaml's lr halved
after half the steps (the paper's schedule), 200 steps of batch 1, one thread (about 25 s
of CPU). Scored on the masked depth with the project's depth metric, and the
mask must keep nearly every pixel the GT calls overlapping.
"""
import numpy as np
import torch

from methods.config import load_config
from bench.synthetic import make_scene
from bench.training.data import TripletDataset
from bench.training.stage1_task import Stage1Task
from methods.volumefusion.config import VolumeFusionConfig
from methods.volumefusion.losses import gt_overlap_mask
from metrics.depth import depth_metrics

STEPS = 200


def test_cpu_config_overfits_one_scene_to_absrel_below_0_05():
    torch.set_num_threads(1)  # two threads spin more than they gain at this size
    torch.manual_seed(0)
    cfg = load_config(VolumeFusionConfig, "volumefusion/cpu.yaml", ["stage1.image_height=48", "stage1.image_width=64"])
    scene = make_scene(seed=0, n_frames=6, hw=(48, 64))
    ds = TripletDataset([scene], cfg.stage1)
    assert len(ds) == 4
    batch = {k: torch.stack([ds[i][k] for i in range(len(ds))]) for k in ds[0]}
    task = Stage1Task()
    model = task.build_model(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr)
    for step in range(STEPS):
        i = step % len(ds)
        if step == STEPS // 2:
            for g in opt.param_groups:
                g["lr"] = cfg.train.lr * 0.5
        loss, _ = task.compute_loss(model, {k: v[i : i + 1] for k, v in batch.items()}, cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        out = model(batch["ref_img"], batch["src_imgs"], batch["K"], batch["ref_to_src"])
    gt = batch["gt_depth"]
    gt_mask, _ = gt_overlap_mask(gt, out["K_feat"], batch["ref_to_src"])
    kept = (out["masked_depth"] > 0) & (gt_mask > 0)
    assert float(kept.sum() / gt_mask.sum()) > 0.9  # the mask keeps the overlapping pixels
    rows = [depth_metrics(out["masked_depth"][j].numpy(), gt[j].numpy()) for j in range(len(ds))]
    abs_rel = np.average([r["abs_rel"] for r in rows], weights=[r["n_valid"] for r in rows])
    assert abs_rel < 0.05
