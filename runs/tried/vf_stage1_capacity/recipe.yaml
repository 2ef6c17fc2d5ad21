# Issue 22.5, a larger C: stage 1 from scratch at C = 8 (cpu.yaml) and at C = 16 (feature and
# cost-volume hourglass channels; the paper's 32), the same data, steps and schedule, so that
# the two differ only in width. The first stage of recipes/vf_stage1_cpu.yaml (96 x 128 input,
# D = 32, lr 1e-3 halved halfway, fp32), 4 epochs, on 40 synthetic train rooms (their first 30
# frames) plus 7-Scenes redkitchen 250-999 (sensor depth, triplets by pose, listed twice).
# Validation: the synthetic val rooms plus the held-out block 0-199. The two stages are
# independent (no init_from): run them side by side, one core each:
#   reconbench train --config runs/tried/vf_stage1_capacity/recipe.yaml --stage c8 --out runs/vf_stage1_capacity --threads 1
#   reconbench train --config runs/tried/vf_stage1_capacity/recipe.yaml --stage c16 --out runs/vf_stage1_capacity --threads 1
# log_c8.csv / curves_c8.png, log_c16.csv / curves_c16.png: the two runs (docs/models.md, "Capacity").
task: volumefusion-stage1
checkpoint: vf_stage1_c16_cpu.pt
stages:
  - name: c8
    base: volumefusion/cpu.yaml
    data: &data
      dataset: synthetic
      scenes: 40
      max_frames: 30
      mix:
        - {dataset: 7scenes, root: ../shared/data/7scenes-redkitchen, split_train: redkitchen-train,
           split_val: redkitchen-val, repeat: 2}
    config: &config
      stage1: {image_height: 96, image_width: 128, depth_planes: 32}
      train: {epochs: 4, lr: 1.0e-3, lr_schedule: halve, precision: fp32, augment: true, val_samples: 240,
              triplet_neighbours: pose, checkpoint_minutes: 5}
  - name: c16
    base: volumefusion/cpu.yaml
    data: *data
    config:
      <<: *config
      stage1: {image_height: 96, image_width: 128, depth_planes: 32, feature_channels: 16, hourglass_channels: 16}
