# colmap: COLMAP through pycolmap with the dataset's known poses (methods/colmap.py).
image_height: 480            # images given to COLMAP: the paper's 480 x 640 input, Sec. 4.1
image_width: 640             # (scenes with smaller frames keep their own size)
max_num_features: 2048       # SIFT features per image (COLMAP's default 8192; small images)
matching: auto               # auto (exhaustive up to exhaustive_max_frames, else sequential) | sequential | exhaustive
exhaustive_max_frames: 30
sequential_overlap: 10
tri_min_angle_deg: 1.5       # COLMAP's default
min_points: 50               # fewer triangulated points: empty reconstruction with the reason
stereo: auto                 # auto: patchmatch where pycolmap.has_cuda, else planesweep (the row label says which)
planesweep:                  # the plane sweep that replaces PatchMatch on CPU builds (as planesweep-tsdf)
  height: 120
  width: 160
  z_min: 0.5                 # z_min, Sec. 3.1
  num_planes: 48             # D, Sec. 3.1
  window: 7
  num_neighbours: 4
  baseline_min: 0.05
  baseline_max: 0.8
  max_view_angle_deg: 35.0
  aggregate: best_k
  best_k: 2
  min_zncc: 0.4
  min_texture_std: 0.015
  geometric_check: true
  consistency_px: 1.0
  consistency_rel_depth: 0.02
  min_consistent: 1
  depth_max: 0.0
patch_match_max_image_size: 640
max_depth: 5.0               # Atlas's COLMAP baseline: depth beyond 5 m dropped
fusion_min_num_pixels: 3     # COLMAP's default 5
fusion_max_reproj_error: 2.0
fusion_max_depth_error: 0.01
fusion_max_normal_error: 20.0  # COLMAP's 10 is for PatchMatch's normals; plane-sweep ones come from depth
normal_window: 7             # plane-sweep normals from the depth averaged over the ZNCC window
poisson_depth: 10            # COLMAP's default 13
poisson_trim: 5.0            # COLMAP's default 10 gives an empty mesh here
poisson_min_points: 1000     # a smaller fused cloud is refused (pycolmap 4.2's Poisson segfaults on 7 points)
isolate: true                # pycolmap's stages in a child process: a native crash fails the scene, not the run
workspace: ""                # "" = temporary, removed afterwards
keep_workspace: false
