# VolumeFusion as the paper sets it (ICCV 2021; readings: docs/paper-readings.md). Trains on 8 GPUs (Sec. 4.1).
# Each field says "paper" (with the section that gives the value) or "ours" (with why).
# tests/test_paper_config.py holds every "paper" value; the dataclass defaults
# (methods/volumefusion/config.py) equal this file.
stage1:
  image_height: 480        # paper: input 480 (H) x 640 (W), Sec. 4.1
  image_width: 640         # paper: Sec. 4.1
  feature_stride: 4        # paper: depth and mask at 120 x 160, Sec. 4.1
  feature_channels: 32     # paper: C = 32 (initial cost volume 96 = 3C), supplement C
  depth_planes: 48         # paper: D = 48, Sec. 3.1
  z_min: 0.5               # paper: z_min = 0.5 m, planes at z_min * D / d, Sec. 3.1
  neighbours: [-1, 1]      # paper: views n-1, n, n+1, Sec. 3.1
  hourglass_channels: 32   # ours: the paper names a stacked hourglass (Sec. 3.1), not its width; C
  hourglass_stacks: 3      # ours: no count given; 3 as PSMNet's stacked hourglass
  mask_threshold: 0.5      # ours: Z^ keeps Z~ where M~ passes it; no value given (0.5: the likelier class)
  alpha_depth: 1.0         # paper: alpha, Sec. 3.4
  beta_mask: 0.5           # paper: beta, Sec. 3.4
  smooth_l1_beta: 1.0      # ours: L_Z is smooth L1 (Sec. 3.1) with no threshold given; the usual 1.0
  fusion_voxel_size: 0.04  # ours: vf-stage1-tsdf is not in the paper; stage 2's 4 cm
  fusion_trunc_voxels: 3.0 # ours: 3 voxels, as Atlas's GT
  fusion_depth_max: 5.0    # ours: m, depth beyond is not integrated (as planesweep-tsdf)
  fusion_bounds_margin: 0.25  # ours: m around the predicted points (as gt-tsdf: holds the band)
stage2:
  voxel_size: 0.04         # paper: 0.04 m per voxel, Sec. 4.1
  train_volume: [160, 160, 48]   # paper: supplement C, x y z with z up as ScanNet (Sec. 4.1 prints 160 x 64 x 160, y up)
  test_volume: [416, 416, 128]   # paper: Sec. 4.1's 416 x 128 x 416 with z up (supplement C: 640 x 640 x 128); a cap
  views_per_volume: 15     # paper: 15 references + 30 neighbours = 45 images per GPU, supplement C
  kernel_size: 3           # ours: the paper asks only for an odd w (Sec. 3.3); 3 as a plain 3D conv
  rotation: discrete       # paper: Discrete Kernel Rotation, Sec. 3.3, supplement D (Alg. 1-3)
  use_depth: true          # paper: the depth channel of V^U, Sec. 3.2
  use_mask: true           # paper: the masked depth Z^ is embedded, Sec. 3.2
  depth_splat: hard        # paper: +1 per voxel hit, averaged over views, Sec. 3.2
  hourglass_channels: 32   # ours: the TSDF head is a stacked hourglass (Sec. 3.4) of no given width
  hourglass_stacks: 3      # ours: no count given
  trunc_voxels: 3.0        # ours: the GT TSDF follows Atlas (Sec. 4.1), whose truncation is 3 voxels
  gamma_tsdf: 2.0          # paper: gamma, Sec. 3.4
  tsdf_loss_voxels: atlas  # ours: observed voxels + never-observed z columns, as Atlas (the paper is silent)
  chunk_voxels: 96         # ours: test-time chunks (bounded memory)
  chunk_overlap: 8         # ours: voxels of context each side of a chunk
  view_mean: observed      # ours: views per voxel (Atlas's average); "all" divides by N as Sec. 3.2 reads
  frustum_max_depth: 0.0   # ours: 0 = the whole frustum; the paper sets no limit
  bounds_margin: 0.2       # ours: test volume margin (m)
  depth_max: 5.0           # ours: predicted depth used for the test bounds and the training views (m)
  frames_stride: 1         # paper: "we use all images for test", supplement C
train:
  epochs: 100              # paper: Sec. 4.1
  lr: 1.0e-4               # paper: initial lr, Sec. 4.1 (the optimiser, Adam, is ours: the paper names none)
  lr_halve_at: 0.5         # paper: halved after 50 of the 100 epochs, Sec. 4.1
  batch_size: 1            # paper: 1 per GPU, supplement C
