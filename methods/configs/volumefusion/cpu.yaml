# A small VolumeFusion that trains and runs on two CPU cores. Only what differs from the
# dataclass defaults (methods/volumefusion/config.py, = the paper's settings) is here:
# the sizes shrink, the structure stays. Each change from the paper is named.
stage1:
  image_height: 192        # paper 480; at 96 x 128 a 10 % depth change moved matches by 0.06 feature px
  image_width: 256         # paper 640 (depth at 48 x 64 with the paper's feature_stride 4)
  feature_channels: 8      # paper 32
  hourglass_channels: 8    # paper 32
  hourglass_stacks: 2      # paper 3
stage2:
  voxel_size: 0.08         # paper 0.04
  train_volume: [48, 48, 40]     # x, y, z with z up (ScanNet, synthetic); paper 160 x 160 x 48 at 4 cm (supplement)
  test_volume: [96, 96, 48]      # cap of the scene-sized test grid; at chunk_voxels 96 one chunk: nothing to stitch
  views_per_volume: 8      # paper 15
  hourglass_channels: 8    # paper 32
  hourglass_stacks: 2      # paper 3
  norm: batch              # ours: test-time statistics that do not depend on the chunk (GroupNorm's do)
  tsdf_loss_voxels: balanced  # not in the paper; atlas (the default) taught "all empty" in 800 CPU steps
  chunk_overlap: 16
train:
  epochs: 20               # paper 100
  lr: 1.0e-3               # paper 1e-4 (smaller batches, shorter schedule); how each shipped model was trained: recipes/
