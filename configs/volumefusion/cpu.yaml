# A small VolumeFusion that trains and runs on two CPU cores. Same structure as paper.yaml;
# only sizes shrink. Each change from the paper is named.
stage1:
  image_height: 192        # paper 480; at 96 x 128 a 10 % depth change moved matches by 0.06 feature px
  image_width: 256         # paper 640
  feature_stride: 4        # as paper: depth at 48 x 64
  feature_channels: 8      # paper 32
  depth_planes: 48         # as paper
  z_min: 0.5               # as paper
  neighbours: [-1, 1]      # as paper
  hourglass_channels: 8    # paper 32
  hourglass_stacks: 2      # paper 3
  mask_threshold: 0.5
  alpha_depth: 1.0
  beta_mask: 0.5
  smooth_l1_beta: 1.0
  fusion_voxel_size: 0.04  # as paper (vf-stage1-tsdf)
  fusion_trunc_voxels: 3.0
  fusion_depth_max: 5.0
  fusion_bounds_margin: 0.25
stage2:
  voxel_size: 0.08         # paper 0.04
  train_volume: [48, 48, 40]     # x, y, z with z up (ScanNet, synthetic); paper 160 x 160 x 48 at 4 cm (supplement)
  test_volume: [96, 96, 48]      # cap of the scene-sized test grid
  views_per_volume: 8      # paper 15
  kernel_size: 3
  rotation: discrete
  use_depth: true
  use_mask: true
  depth_splat: hard
  hourglass_channels: 8    # paper 32
  hourglass_stacks: 2      # paper 3
  norm: batch              # ours: test-time statistics that do not depend on the chunk (GroupNorm's do)
  trunc_voxels: 3.0
  gamma_tsdf: 2.0
  tsdf_loss_voxels: balanced  # not in the paper; atlas (paper.yaml) taught "all empty" in 800 CPU steps
  chunk_voxels: 96          # the whole test volume is one chunk: nothing to stitch
  chunk_overlap: 16
  view_mean: observed     # views per voxel (Atlas's average); "all" divides by N as Sec. 3.2 reads
  frustum_max_depth: 0.0   # 0 = whole frustum, as Sec. 3.2
  bounds_margin: 0.2       # test volume margin (m), not in the paper
  depth_max: 5.0           # predicted depth used for the test bounds (m), not in the paper
  frames_stride: 1         # every frame is a reference at test time
train:
  epochs: 20               # paper 100
  lr: 1.0e-3               # paper 1e-4 (smaller batches, shorter schedule); the shipped stage-2 models used 3e-3
  lr_halve_at: 0.5
  batch_size: 1
