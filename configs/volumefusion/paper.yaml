# VolumeFusion as the paper sets it (ICCV 2021; ../shared/PAPER.md). Trains on 8 GPUs.
stage1:
  image_height: 480        # input 480 x 640, Sec. 4.1
  image_width: 640
  feature_stride: 4        # depth and mask at 120 x 160
  feature_channels: 32     # C, Sec. 3.1
  depth_planes: 48         # D, Sec. 3.1
  z_min: 0.5               # z_min (m), planes at z_min * D / d, Sec. 3.1
  neighbours: [-1, 1]      # views n-1, n+1, Sec. 3.1
  hourglass_channels: 32
  hourglass_stacks: 3
  mask_threshold: 0.5      # M~ > 0.5, Sec. 3.1
  alpha_depth: 1.0         # alpha, Sec. 3.3
  beta_mask: 0.5           # beta, Sec. 3.3
  smooth_l1_beta: 1.0      # smooth L1 of L_Z, Sec. 3.1 (threshold not given: the usual 1.0)
  fusion_voxel_size: 0.04  # vf-stage1-tsdf: TSDF integration at 4 cm, Sec. 4.1
  fusion_trunc_voxels: 3.0 # truncation in voxels (Atlas)
  fusion_depth_max: 5.0    # m, depth beyond is not integrated (as planesweep-tsdf)
  fusion_bounds_margin: 0.25  # m around the predicted points (as gt-tsdf)
stage2:
  voxel_size: 0.04         # 4 cm, Sec. 4.1
  train_volume: [160, 160, 48]   # supplement, x y z with z up as ScanNet (Sec. 4.1 prints 160 x 64 x 160, y up)
  test_volume: [416, 416, 128]   # Sec. 4.1's sizes in z-up order (supplement: 640 x 640 x 128)
  views_per_volume: 15     # 15 references + 30 neighbours = 45 images per GPU, Sec. 4.1
  kernel_size: 3           # w, Sec. 3.2
  rotation: discrete       # PosedConv, Sec. 3.2 / supplement Alg. 1-3
  use_depth: true
  use_mask: true
  depth_splat: hard
  hourglass_channels: 32
  hourglass_stacks: 3
  trunc_voxels: 3.0
  gamma_tsdf: 2.0          # gamma, Sec. 3.3
  tsdf_loss_voxels: atlas  # observed voxels + never-observed z columns, as Atlas (the paper is silent)
  chunk_voxels: 96         # test-time chunks (bounded memory), not in the paper
  chunk_overlap: 8
  view_mean: observed     # views per voxel (Atlas's average); "all" divides by N as Sec. 3.2 reads
  frustum_max_depth: 0.0   # 0 = whole frustum, as Sec. 3.2
  bounds_margin: 0.2       # test volume margin (m), not in the paper
  depth_max: 5.0           # predicted depth used for the test bounds (m), not in the paper
  frames_stride: 1         # every key frame is a reference at test time
train:
  epochs: 100              # Sec. 4.1
  lr: 1.0e-4               # Adam, Sec. 4.1
  lr_halve_at: 0.5         # halved after 50 epochs
  batch_size: 1
