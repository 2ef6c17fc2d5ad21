stage1:
  image_height: 96
  image_width: 128
  feature_stride: 4
  feature_channels: 8
  depth_planes: 32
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
  rotation: none
  use_depth: true
  use_mask: true
  depth_splat: hard
  hourglass_channels: 8
  hourglass_stacks: 2
  trunc_voxels: 3.0
  gamma_tsdf: 2.0
  tsdf_loss_voxels: balanced
  chunk_voxels: 64
  chunk_overlap: 8
  view_mean: observed
  frustum_max_depth: 0.0
  bounds_margin: 0.2
  depth_max: 5.0
  frames_stride: 1
  norm: group
train:
  epochs: 5
  lr: 0.003
  lr_halve_at: 0.5
  batch_size: 1
  seed: 0
  num_workers: 0
  train_scenes: 0
  val_every: 1
  amp: false
  grad_clip: 0.0
  frames_per_scene: 0
  init: methods/checkpoints/vf_stage1_cpu.pt
