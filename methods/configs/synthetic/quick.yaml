# The quick synthetic benchmark used by `reconbench run --quick`: a few small scenes,
# written to <data-dir>/synthetic-quick so that it never mixes with the full one.
# Only what differs from SyntheticConfig's defaults (bench/synthetic/config.py).
train_scenes: 2
val_scenes: 1
test_scenes: 2
frames: 20
color_hw: [240, 320]
depth_hw: [120, 160]
gt_ray_hw: [240, 320]     # the colour grid: one cast per frame serves both
