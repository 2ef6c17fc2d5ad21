# Issue 22.6, Atlas on real frames: the shipped atlas_cpu.pt continued end to end on 40
# synthetic train rooms and 7-Scenes redkitchen 250-999 (its key frames, the GT TSDF fused
# from the sensor depth of every frame) listed 40 times, so that half of each epoch's crops are
# real (runs/tried/atlas_mixed listed it 8 times: a sixth, and the held-out block stayed
# empty). Validation: the synthetic val rooms plus the held-out block 0-199.
#   reconbench train --config runs/tried/atlas_real/recipe.yaml --out runs/atlas_real --threads 1
task: atlas
checkpoint: atlas_real_cpu.pt
stages:
  - name: real-half
    base: volumefusion/cpu.yaml
    data:
      dataset: synthetic
      scenes: 40
      mix:
        - {dataset: 7scenes, root: ../shared/data/7scenes-redkitchen, split_train: redkitchen-train,
           split_val: redkitchen-val, key_frames: default, repeat: 40}
    config:
      train: {init: methods/checkpoints/atlas_cpu.pt, freeze: [], epochs: 4, lr: 3.0e-4, lr_schedule: cosine,
              lr_min: 1.0e-5, warmup_steps: 50, ema_decay: 0.998, checkpoint_minutes: 5.0}
