# Tried, not finished (stopped at step 2 193 of 5 000 in session 14; runs/README.md).
# The ImageNet-feature stage 1 of runs/tried/vf_stage1_imagenet/recipe.yaml with real frames in its data
# (issue 31's ablation: the same init and recipe, about the same steps; only the data differs): 70
# synthetic train rooms (3 360 triplets) plus 7-Scenes redkitchen seq-01 frames 250-999 twice (pose
# triplets, its sensor depth): 5 000 steps against the 100 rooms' 4 800. Validation: synthetic val
# plus the held-out redkitchen block (frames 0-199).
#   reconbench train --config runs/tried/vf_stage1_imagenet_mixed/recipe.yaml --out runs/vf_stage1_imagenet_mixed --threads 1
task: volumefusion-stage1
checkpoint: vf_stage1_imagenet_mixed_cpu.pt
stages:
  - name: imagenet-features-mixed
    base: volumefusion/cpu.yaml
    data:
      dataset: synthetic
      scenes: 70
      mix:
        - {dataset: 7scenes, root: ../shared/data/7scenes-redkitchen, split_train: redkitchen-train,
           split_val: redkitchen-val, repeat: 2}
    config:
      stage1: {feature_backbone: efficientnet_lite0}
      train: {init: methods/checkpoints/vf_stage1_cpu.pt, epochs: 1, lr: 5.0e-4, lr_schedule: cosine, lr_min: 1.0e-5,
              warmup_steps: 100, ema_decay: 0.998, augment: true, photometric: strong, encoder_lr_scale: 0.1,
              val_samples: 240, triplet_neighbours: pose, checkpoint_minutes: 5.0}
