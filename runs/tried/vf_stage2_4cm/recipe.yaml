# Issue 22.5, finer voxels: the real-data variant's stage 2 (volumefusion_mixed_cpu.pt)
# continued at the paper's 4 cm voxels (cpu.yaml: 8 cm) on the same mix (40 synthetic train
# rooms plus 7-Scenes redkitchen 250-999 as key frames, listed 8 times), its stage 1 frozen.
# The training crop keeps about cpu.yaml's cost per step (64 x 64 x 48 voxels: 2.56 x 2.56 x
# 1.92 m, the paper's 48 voxels of height); the test grid's cap doubles in voxels (the same
# extent in metres). Validation: the synthetic val rooms plus the held-out block 0-199.
# Its validation loss still fell at the end of the first stage's 4 epochs, so a second stage
# continues it 5 epochs more at a lower rate.
#   reconbench train --config runs/tried/vf_stage2_4cm/recipe.yaml --out runs/vf_stage2_4cm --threads 1
# log.csv / curves.png: the first stage; log_continued.csv / curves_continued.png: the second.
task: volumefusion
checkpoint: volumefusion_4cm_cpu.pt
stages:
  - name: mixed-4cm
    base: volumefusion/cpu.yaml
    data:
      dataset: synthetic
      scenes: 40
      mix:
        - {dataset: 7scenes, root: ../shared/data/7scenes-redkitchen, split_train: redkitchen-train,
           split_val: redkitchen-val, key_frames: default, repeat: 8}
    config:
      stage2: {voxel_size: 0.04, train_volume: [64, 64, 48], test_volume: [192, 192, 96], chunk_overlap: 16}
      train: {init: methods/checkpoints/volumefusion_mixed_cpu.pt, freeze: [stage1],
              epochs: 4, lr: 3.0e-4, lr_schedule: cosine, lr_min: 1.0e-5, warmup_steps: 50, ema_decay: 0.998,
              checkpoint_minutes: 5.0}
  - name: continued
    base: volumefusion/cpu.yaml
    init_from: mixed-4cm
    data:
      dataset: synthetic
      scenes: 40
      mix:
        - {dataset: 7scenes, root: ../shared/data/7scenes-redkitchen, split_train: redkitchen-train,
           split_val: redkitchen-val, key_frames: default, repeat: 8}
    config:
      stage2: {voxel_size: 0.04, train_volume: [64, 64, 48], test_volume: [192, 192, 96], chunk_overlap: 16}
      train: {freeze: [stage1], epochs: 5, lr: 2.0e-4, lr_schedule: cosine, lr_min: 1.0e-5, warmup_steps: 20,
              ema_decay: 0.998, checkpoint_minutes: 5.0}
