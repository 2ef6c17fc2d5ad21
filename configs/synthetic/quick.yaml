# The quick synthetic benchmark used by `reconbench run --quick`: a few small scenes,
# written to <data-dir>/synthetic-quick so that it never mixes with the full one.
seed: 0
train_scenes: 2
val_scenes: 1
test_scenes: 2
frames: 20
color_hw: [240, 320]
depth_hw: [120, 160]
hfov_deg: 58.0
key_translation_m: 0.1
key_rotation_deg: 15.0
kinds: [room, lshape, corridor]
gt_max_edge_m: 0.05
gt_depth_max: 3.0
gt_ray_hw: [240, 320]     # the colour grid: one cast per frame serves both
jpeg_quality: 92
noise_sigma: 1.5
exposure_spread: 0.08
