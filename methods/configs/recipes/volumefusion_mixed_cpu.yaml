# VolumeFusion with stage 2 fine-tuned on real frames (issue 22), a named variant beside the
# synthetic-only volumefusion_cpu.pt (`--checkpoint volumefusion=methods/checkpoints/
# volumefusion_mixed_cpu.pt`): the shipped volumefusion_cpu.pt's stage 2 continued on the
# real-data stage 1 (vf_stage1_mixed_cpu.pt, frozen), on 40 synthetic train rooms mixed with
# 7-Scenes redkitchen seq-01 frames 250-999 as the benchmark gives a real sequence: its key
# frames (0.1 m / 15 deg), neighbours by pose, the GT TSDF fused from the sensor depth of
# every frame, the crops cut in the upright world (geometry.upright). Best epoch: the first.
# Validation: the synthetic val rooms plus the held-out block 0-199.
#   reconbench train --config recipes/volumefusion_mixed_cpu.yaml --out runs/vf_stage2_mixed --threads 1
task: volumefusion
checkpoint: volumefusion_mixed_cpu.pt
stages:
  - name: mixed
    base: volumefusion/cpu.yaml
    data:
      dataset: synthetic
      scenes: 40
      mix:
        - {dataset: 7scenes, root: ../shared/data/7scenes-redkitchen, split_train: redkitchen-train,
           split_val: redkitchen-val, key_frames: default, repeat: 8}
    config:
      train: {init: [methods/checkpoints/volumefusion_cpu.pt, methods/checkpoints/vf_stage1_mixed_cpu.pt], freeze: [stage1],
              epochs: 3, lr: 2.0e-4, lr_schedule: cosine, lr_min: 1.0e-5, warmup_steps: 50, ema_decay: 0.998,
              checkpoint_minutes: 5.0}
