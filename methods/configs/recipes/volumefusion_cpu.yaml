# The recipe of methods/checkpoints/volumefusion_cpu.pt (volumefusion, the paper's model):
# stage 2 trained on the frozen shipped stage 1 (recipes/vf_stage1_cpu.yaml), 100 rooms,
# 20 epochs / 8 000 crops, bf16 (84 min over two sessions on one core: `--resume`).
#   reconbench train --config recipes/volumefusion_cpu.yaml --out runs/vf_stage2 --threads 1
# The four ablations (recipes/volumefusion_*_cpu.yaml) extend this file.
task: volumefusion
checkpoint: volumefusion_cpu.pt
stages:
  - name: stage2
    base: volumefusion/cpu.yaml
    config:
      train: {init: methods/checkpoints/vf_stage1_cpu.pt, freeze: [stage1], epochs: 20, lr: 1.0e-3,
              lr_schedule: cosine, lr_min: 1.0e-5, warmup_steps: 100, ema_decay: 0.999, checkpoint_minutes: 5.0}
