# Stage 1 fine-tuned on real frames (issue 22): the shipped vf_stage1_cpu.pt, continued on
# the synthetic train rooms mixed with 7-Scenes redkitchen seq-01 frames 250-999 (its sensor
# depth; holes are unknown to both losses), triplets chosen by pose (every frame a
# reference, neighbours at the trained 0.1 m) so a 30 Hz sequence gives trained baselines.
# Validation: the synthetic val rooms plus the held-out redkitchen block (frames 0-199).
#   reconbench train --config recipes/vf_stage1_mixed_cpu.yaml --out runs/vf_stage1_mixed --threads 1
task: volumefusion-stage1
checkpoint: vf_stage1_mixed_cpu.pt
stages:
  - name: mixed
    base: volumefusion/cpu.yaml
    data:
      dataset: synthetic
      scenes: 40
      mix:
        - {dataset: 7scenes, root: ../shared/data/7scenes-redkitchen, split_train: redkitchen-train,
           split_val: redkitchen-val, repeat: 2}
    config:
      train: {init: methods/checkpoints/vf_stage1_cpu.pt, epochs: 2, lr: 2.0e-4, lr_schedule: cosine, lr_min: 1.0e-5,
              warmup_steps: 100, ema_decay: 0.999, augment: true, val_samples: 240, triplet_neighbours: pose,
              checkpoint_minutes: 5}
