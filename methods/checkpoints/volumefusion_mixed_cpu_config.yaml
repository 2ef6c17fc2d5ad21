stage1:
  image_height: 192
  image_width: 256
  feature_stride: 4
  feature_channels: 8
  depth_planes: 48
  z_min: 0.5
  neighbours:
  - -1
  - 1
  neighbour_selection: pose
  neighbour_rule:
    target_baseline_m: 0.1
    min_baseline_m: 0.02
    max_baseline_m: 0.6
    max_view_angle_deg: 30.0
    min_overlap: 0.5
    min_separation_m: 0.02
  hourglass_channels: 8
  hourglass_stacks: 2
  mask_threshold: 0.5
  alpha_depth: 1.0
  beta_mask: 0.5
  norm: group
  smooth_l1_beta: 1.0
stage2:
  voxel_size: 0.08
  train_volume:
  - 48
  - 48
  - 40
  test_volume:
  - 96
  - 96
  - 48
  views_per_volume: 8
  kernel_size: 3
  rotation: discrete
  use_depth: true
  use_mask: true
  depth_splat: hard
  hourglass_channels: 8
  hourglass_stacks: 2
  trunc_voxels: 3.0
  gamma_tsdf: 2.0
  tsdf_loss_voxels: balanced
  chunk_voxels: 96
  chunk_overlap: 16
  view_mean: observed
  frustum_max_depth: 0.0
  bounds_margin: 0.2
  depth_max: 5.0
  frames_stride: 1
  norm: batch
train:
  epochs: 3
  lr: 0.0002
  lr_schedule: cosine
  lr_halve_at: 0.5
  lr_min: 1.0e-05
  warmup_steps: 50
  ema_decay: 0.998
  augment: false
  precision: auto
  batch_size: 1
  seed: 0
  num_workers: 0
  train_scenes: 0
  val_every: 1
  val_samples: 0
  checkpoint_minutes: 5.0
  grad_clip: 0.0
  frames_per_scene: 0
  init:
  - methods/checkpoints/volumefusion_cpu.pt
  - methods/checkpoints/vf_stage1_mixed_cpu.pt
  freeze:
  - stage1
  triplet_neighbours: index
