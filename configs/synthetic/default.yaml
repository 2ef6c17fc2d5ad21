# The built-in synthetic benchmark (bench/synthetic). Generated on first use into
# ~/.cache/reconbench/synthetic (or $RECONBENCH_DATA, or --data-dir).
seed: 0
train_scenes: 100        # stage-1 val tracks train from about this many rooms
val_scenes: 10
test_scenes: 8
frames: 50                 # key frames per scene
color_hw: [480, 640]       # ScanNet colour as Atlas resizes it
depth_hw: [240, 320]       # ScanNet depth (480 x 640) halved for CPU
hfov_deg: 58.0             # ScanNet colour camera
key_translation_m: 0.1     # ScanNet key frames (Atlas / NeuralRecon): 0.1 m ...
key_rotation_deg: 15.0     # ... or 15 degrees
kinds: [room, lshape, corridor]
gt_max_edge_m: 0.05        # GT mesh edges <= 5 cm (4 cm voxels)
gt_depth_max: 3.0          # GT fusion depth_max: farther surfaces are not in the scan
gt_ray_hw: [480, 640]
jpeg_quality: 92
noise_sigma: 1.5
exposure_spread: 0.08
