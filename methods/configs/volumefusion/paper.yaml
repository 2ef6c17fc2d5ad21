# VolumeFusion as the paper sets it (ICCV 2021; readings: docs/paper-readings.md). Trains on 8 GPUs (Sec. 4.1).
# The dataclass defaults (methods/volumefusion/config.py) are the paper's settings, so this
# file overrides nothing: it names every value the paper gives, with the section that gives
# it, and tests/test_paper_config.py checks each against the default it restates. The other
# fields are ours (declared `ours(value, why)` in config.py).
stage1:
  image_height: 480        # paper: input 480 (H) x 640 (W), Sec. 4.1
  image_width: 640         # paper: Sec. 4.1
  feature_stride: 4        # paper: depth and mask at 120 x 160, Sec. 4.1
  feature_channels: 32     # paper: C = 32 (initial cost volume 96 = 3C), supplement C
  depth_planes: 48         # paper: D = 48, Sec. 3.1
  z_min: 0.5               # paper: z_min = 0.5 m, planes at z_min * D / d, Sec. 3.1
  neighbours: [-1, 1]      # paper: views n-1, n, n+1, Sec. 3.1
  alpha_depth: 1.0         # paper: alpha, Sec. 3.4
  beta_mask: 0.5           # paper: beta, Sec. 3.4
stage2:
  voxel_size: 0.04         # paper: 0.04 m per voxel, Sec. 4.1
  train_volume: [160, 160, 48]   # paper: supplement C, x y z with z up as ScanNet (Sec. 4.1 prints 160 x 64 x 160, y up)
  test_volume: [416, 416, 128]   # paper: Sec. 4.1's 416 x 128 x 416 with z up (supplement C: 640 x 640 x 128); a cap
  views_per_volume: 15     # paper: 15 references + 30 neighbours = 45 images per GPU, supplement C
  rotation: discrete       # paper: Discrete Kernel Rotation, Sec. 3.3, supplement D (Alg. 1-3)
  use_depth: true          # paper: the depth channel of V^U, Sec. 3.2
  use_mask: true           # paper: the masked depth Z^ is embedded, Sec. 3.2
  depth_splat: hard        # paper: +1 per voxel hit, averaged over views, Sec. 3.2
  gamma_tsdf: 2.0          # paper: gamma, Sec. 3.4
  frames_stride: 1         # paper: "we use all images for test", supplement C
train:
  epochs: 100              # paper: Sec. 4.1
  lr: 1.0e-4               # paper: initial lr, Sec. 4.1 (the optimiser, Adam, is ours: the paper names none)
  lr_halve_at: 0.5         # paper: halved after 50 of the 100 epochs, Sec. 4.1
  batch_size: 1            # paper: 1 per GPU, supplement C
