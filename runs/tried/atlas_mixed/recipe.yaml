# Atlas fine-tuned on real frames (issue 22): the shipped atlas_cpu.pt, continued on 40
# synthetic train rooms mixed with 7-Scenes redkitchen seq-01 frames 250-999 as the benchmark
# gives a real sequence: its key frames (0.1 m / 15 deg), the GT TSDF fused from the sensor
# depth of every frame. Validation: the synthetic val rooms plus the held-out block 0-199.
#   reconbench train --config runs/tried/atlas_mixed/recipe.yaml --out runs/atlas_mixed --threads 1 --resume
# log.csv / curves.png: the first run (5 epochs, crops in 7-Scenes' tilted world frame);
# log_upright.csv / curves_upright.png: the same with `--set train.epochs=3` once crops were
# cut upright (geometry.upright). Neither shipped (docs/models.md, "Real training data").
task: atlas
checkpoint: atlas_mixed_cpu.pt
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
      train: {init: methods/checkpoints/atlas_cpu.pt, freeze: [], epochs: 5, lr: 2.0e-4, lr_schedule: cosine,
              lr_min: 1.0e-5, warmup_steps: 50, ema_decay: 0.998, checkpoint_minutes: 5.0}
