# VolumeFusion's stage 2 on all the training data there is (issue 22.3 + 22.4): the real-data
# variant volumefusion_mixed_cpu.pt continued on 20 default synthetic rooms, the 40 rooms of
# synthetic/wide.yaml and redkitchen 250-999 (key frames, x 8), stage 1 frozen, crops upright.
#   reconbench train --config runs/tried/vf_stage2_wide/recipe.yaml --out runs/vf_stage2_wide --threads 1
# Not shipped: level with volumefusion_mixed_cpu.pt everywhere (docs/models.md, "Wider synthetic data").
task: volumefusion
checkpoint: volumefusion_wide_cpu.pt
stages:
  - name: wide
    base: volumefusion/cpu.yaml
    data:
      dataset: synthetic
      scenes: 20
      mix:
        - {dataset: synthetic, synthetic_config: synthetic/wide.yaml, scenes: 40}
        - {dataset: 7scenes, root: ../shared/data/7scenes-redkitchen, split_train: redkitchen-train,
           split_val: redkitchen-val, key_frames: default, repeat: 8}
    config:
      train: {init: methods/checkpoints/volumefusion_mixed_cpu.pt, freeze: [stage1],
              epochs: 2, lr: 1.0e-4, lr_schedule: cosine, lr_min: 1.0e-5, warmup_steps: 50, ema_decay: 0.998,
              checkpoint_minutes: 5.0}
