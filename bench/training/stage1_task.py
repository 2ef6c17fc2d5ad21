"""Training task `volumefusion-stage1`: Stage1Net on reference-neighbour triplets with
alpha L_Z + beta L_M (Sec. 3.1, 3.4)."""
from __future__ import annotations

import torch

from bench.training import DataArgs
from bench.training.data import TripletDataset, training_scenes
from methods.volumefusion.losses import stage1_loss
from methods.volumefusion.config import VolumeFusionConfig
from methods.volumefusion.stage1 import ARCH_FIELDS, Stage1Net


class Stage1Task:
    name = "volumefusion-stage1"
    config_cls = VolumeFusionConfig  # its stage1 and train sections
    # config fields a checkpoint must share with the config it is resumed or used with
    arch_fields = {"stage1": ARCH_FIELDS}
    # best.pt: the lowest validation AbsRel on the GT overlap mask (depth accuracy decides
    # what fusion makes of the depth; the loss mixes it with the mask)
    select_metric = "abs_rel"

    def build_model(self, cfg) -> torch.nn.Module:
        return Stage1Net(cfg.stage1)

    def build_datasets(self, cfg, data: DataArgs):
        hw = (cfg.stage1.image_height, cfg.stage1.image_width)
        how = cfg.train.triplet_neighbours
        train = TripletDataset(training_scenes(data, "train", hw), cfg.stage1, augment=cfg.train.augment,
                               seed=cfg.train.seed, neighbours=how, photometric=cfg.train.photometric)
        val = TripletDataset(training_scenes(data, "val", hw), cfg.stage1, neighbours=how)
        if len(train) == 0:
            raise ValueError(f"{data.dataset} split {data.split_train}: no reference frame with both neighbours")
        return train, val

    def compute_loss(self, model, batch, cfg):
        out = model(batch["ref_img"], batch["src_imgs"], batch["K"], batch["ref_to_src"])
        return stage1_loss(out, batch["gt_depth"], batch["ref_to_src"], cfg.stage1)
