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
  hourglass_channels: 8
  hourglass_stacks: 2
  mask_threshold: 0.5
  alpha_depth: 1.0
  beta_mask: 0.5
  norm: group
  smooth_l1_beta: 1.0
  fusion_voxel_size: 0.04
  fusion_trunc_voxels: 3.0
  fusion_depth_max: 5.0
  fusion_bounds_margin: 0.25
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
  rotation: interp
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
  epochs: 20
  lr: 0.001
  lr_schedule: cosine
  lr_halve_at: 0.5
  lr_min: 1.0e-05
  warmup_steps: 100
  ema_decay: 0.999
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
  init: methods/checkpoints/vf_stage1_cpu.pt
  freeze:
  - stage1
