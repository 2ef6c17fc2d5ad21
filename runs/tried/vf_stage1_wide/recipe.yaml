# Stage 1 on wider synthetic data (issue 22.4): the shipped vf_stage1_cpu.pt continued on
# 20 of the default train rooms plus the 40 rooms of synthetic/wide.yaml (key-frame
# spacing 0.05-0.4 m and turns up to 30 degrees drawn per scene, open-plan rooms with views
# past 5 m, flat low-texture paint, four cameras, Kinect and time-of-flight depth), triplets
# by pose (every frame a reference, its neighbours as inference picks them: the trained
# 0.1 m where the spacing allows, the nearest frames where it does not). No real frame.
# Validation: the default synthetic val rooms plus the 6 wide val rooms.
#   reconbench train --config runs/tried/vf_stage1_wide/recipe.yaml --out runs/vf_stage1_wide --threads 1
# Not shipped (docs/models.md, "Wider synthetic data"). Its log's AbsRel columns are NaN: a sample
# without a valid GT pixel made the epoch mean NaN (fixed since in bench/training/loop.py).
task: volumefusion-stage1
checkpoint: vf_stage1_wide_cpu.pt
stages:
  - name: wide
    base: volumefusion/cpu.yaml
    data:
      dataset: synthetic
      scenes: 20
      mix:
        - {dataset: synthetic, synthetic_config: synthetic/wide.yaml, scenes: 40}
    config:
      train: {init: methods/checkpoints/vf_stage1_cpu.pt, epochs: 1, lr: 1.0e-4, lr_schedule: cosine, lr_min: 1.0e-5,
              warmup_steps: 100, ema_decay: 0.999, augment: true, val_samples: 240, triplet_neighbours: pose,
              checkpoint_minutes: 5}
