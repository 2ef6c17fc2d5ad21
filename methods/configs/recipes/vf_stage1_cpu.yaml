# The recipe of methods/checkpoints/vf_stage1_cpu.pt (VolumeFusion's stage 1, used by
# vf-stage1-tsdf): three runs, each warm-started from the one before (docs/models.md).
#   reconbench train --config recipes/vf_stage1_cpu.yaml --out runs/vf_stage1 --threads 1
# runs them in order into runs/vf_stage1/<stage>/; the last stage's best.pt is what ships.
# Shipped: each stage's best.pt was copied to methods/checkpoints/vf_stage1_cpu.pt and the
# next stage started from there (the saved train.init names that copy).
task: volumefusion-stage1
checkpoint: vf_stage1_cpu.pt
stages:
  # 96 x 128 input, D = 32, from scratch: 4 epochs, 4 480 steps (40 rooms x 28 triplets of
  # their first 30 frames), lr 1e-3 halved after 2 epochs, fp32 (31.7 min, one core)
  - name: s96x128
    base: volumefusion/cpu.yaml
    data: {scenes: 40, max_frames: 30}
    config:
      stage1: {image_height: 96, image_width: 128, depth_planes: 32}
      train: {epochs: 4, lr: 1.0e-3, lr_schedule: halve, precision: fp32}
  # cpu.yaml's 192 x 256, D = 48: the weights do not depend on the input size or D.
  # 100 rooms x 48 triplets, 3 epochs, 14 400 steps, bf16 (77 min, one core)
  - name: s192x256
    base: volumefusion/cpu.yaml
    init_from: s96x128
    config:
      train: {epochs: 3, lr: 5.0e-4, lr_schedule: cosine, lr_min: 1.0e-5, warmup_steps: 200, ema_decay: 0.999,
              augment: true, val_samples: 240}
  # a fine-tune once cameras and sample grids stayed fp32 under bf16: 1 epoch at 2e-4 (27 min)
  - name: finetune
    base: volumefusion/cpu.yaml
    init_from: s192x256
    config:
      train: {epochs: 1, lr: 2.0e-4, lr_schedule: cosine, lr_min: 1.0e-5, warmup_steps: 100, ema_decay: 0.999,
              augment: true, val_samples: 240}
