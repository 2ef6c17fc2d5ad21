# The recipe of methods/checkpoints/atlas_cpu.pt (atlas): two runs (docs/models.md).
#   reconbench train --config recipes/atlas_cpu.yaml --out runs/atlas --threads 1
# Shipped: the first run's best.pt was copied to methods/checkpoints/atlas_cpu.pt and the
# second started from there (the saved train.init names that copy).
task: atlas
checkpoint: atlas_cpu.pt
stages:
  # stage 2's recipe (recipes/volumefusion_cpu.yaml) with Atlas's 2D extractor initialised
  # from the shipped stage 1 and kept: 20 epochs, 8 000 crops, bf16 (58 min, one core)
  - name: frozen-features
    base: volumefusion/cpu.yaml
    config:
      train: {init: methods/checkpoints/vf_stage1_cpu.pt, freeze: [features], epochs: 20, lr: 1.0e-3,
              lr_schedule: cosine, lr_min: 1.0e-5, warmup_steps: 100, ema_decay: 0.999, checkpoint_minutes: 5.0}
  # then end to end, its extractor free as in Atlas itself: 10 epochs at 5e-4 (56 min)
  - name: end-to-end
    base: volumefusion/cpu.yaml
    init_from: frozen-features
    config:
      train: {freeze: [], epochs: 10, lr: 5.0e-4, lr_schedule: cosine, lr_min: 1.0e-5, warmup_steps: 100,
              ema_decay: 0.999, checkpoint_minutes: 5.0}
