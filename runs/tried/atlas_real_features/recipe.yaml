# Issue 22.6, Atlas on real frames, with 2D features that have seen real images: the shipped
# atlas_cpu.pt's 3D head on the 2D extractor of the real-data stage 1 (vf_stage1_mixed_cpu.pt,
# trained on redkitchen 250-999 and synthetic rooms), kept fixed as in atlas_cpu.yaml's first
# stage, the head retrained on 40 synthetic train rooms plus redkitchen 250-999 (key frames,
# listed 40 times: half of each epoch's crops real). runs/tried/atlas_real trained the
# extractor too and stayed empty on the held-out block. Validation: the synthetic val rooms
# plus the held-out block 0-199, each also apart (log.csv val_synthetic_*, val_7scenes_*).
#   reconbench train --config runs/tried/atlas_real_features/recipe.yaml --out runs/atlas_real_features --threads 1
task: atlas
checkpoint: atlas_real_features_cpu.pt
stages:
  - name: real-features
    base: volumefusion/cpu.yaml
    data:
      dataset: synthetic
      scenes: 40
      mix:
        - {dataset: 7scenes, root: ../shared/data/7scenes-redkitchen, split_train: redkitchen-train,
           split_val: redkitchen-val, key_frames: default, repeat: 40}
    config:
      train: {init: [methods/checkpoints/atlas_cpu.pt, methods/checkpoints/vf_stage1_mixed_cpu.pt], freeze: [features],
              epochs: 4, lr: 5.0e-4, lr_schedule: cosine, lr_min: 1.0e-5, warmup_steps: 50, ema_decay: 0.998,
              checkpoint_minutes: 5.0}
