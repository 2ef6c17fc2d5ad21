# ScanNet's real sizes and file quirks (issue 13): colour 1296 x 968 and depth 640 x 480
# as the SensReader exports them, poses printed with 6 decimals (`%f`), Kinect-like
# depth noise and holes. Catches what only real files show (intrinsics of two sizes,
# nearly orthonormal poses, depth with gaps). Only what differs from SyntheticConfig's
# defaults (bench/synthetic/config.py). Write it and run it with
#   reconbench synth --config synthetic/scannet-sizes.yaml --out DIR --split test
#   reconbench run --dataset synthetic --root DIR
train_scenes: 0
val_scenes: 0
test_scenes: 2
frames: 20
color_hw: [968, 1296]      # ScanNet colour
depth_hw: [480, 640]       # ScanNet depth (gt_ray_hw keeps its 480 x 640: visibility on those rays)
pose_decimals: 6           # ScanNet's exporter: `%f`
depth_noise: 1.0           # Kinect v1 axial noise (Nguyen et al. 2012)
depth_holes: 0.02          # 2 % of pixels in blobs, plus edge shadows
