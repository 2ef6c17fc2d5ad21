# planesweep-tsdf: classical plane-sweep stereo (ZNCC) + TSDF fusion (methods/planesweep.py).
# Plane hypotheses are VolumeFusion's stage-1 planes; fusion is the shared 4 cm TSDF.
stereo:
  height: 120              # depth resolution, as the paper's stage-1 depth (120 x 160), Sec. 4.1
  width: 160
  z_min: 0.5               # z_min (m), plane d at z_min * D / d, Sec. 3.1
  num_planes: 48           # D, Sec. 3.1
  window: 7                # ZNCC window (pixels, odd)
  num_neighbours: 4        # source views per reference, nearest in time first
  baseline_min: 0.05       # m
  baseline_max: 0.8        # m
  max_view_angle_deg: 35.0 # between optical axes
  aggregate: best_k        # mean | best_k (mean of the k best neighbours: occlusion-robust)
  best_k: 2
  min_zncc: 0.4            # aggregated ZNCC below this: invalid
  min_texture_std: 0.015   # reference window std (intensity 0..1) below this: invalid
  geometric_check: true    # multi-view forward-backward consistency (second pass)
  consistency_px: 1.0
  consistency_rel_depth: 0.02
  min_consistent: 1
  depth_max: 0.0           # 0: keep every depth the planes allow (24 m)
reference_stride: 1
voxel_size: 0.04           # 4 cm, Sec. 4.1
trunc_voxels: 3.0          # 3-voxel truncation (Atlas)
depth_max: 5.0             # m, stereo depth beyond this is not integrated
min_weight: 1.5            # voxels seen by a single frame are dropped (floaters)
depth_output: stereo       # stereo (the filtered depth maps) | mesh (rendered from the fused mesh)
