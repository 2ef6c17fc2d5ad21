# ScanNet's real sizes and file quirks (issue 13): colour 1296 x 968 and depth 640 x 480
# as the SensReader exports them, poses printed with 6 decimals (`%f`), Kinect-like
# depth noise and holes. Catches what only real files show (intrinsics of two sizes,
# nearly orthonormal poses, depth with gaps). Write it and run it with
#   reconbench synth --config configs/synthetic/scannet-sizes.yaml --out DIR --split test
#   reconbench run --dataset synthetic --root DIR
seed: 0
train_scenes: 0
val_scenes: 0
test_scenes: 2
frames: 20
color_hw: [968, 1296]      # ScanNet colour
depth_hw: [480, 640]       # ScanNet depth
hfov_deg: 58.0             # ScanNet colour camera (fx 1170 px at 1296 px)
key_translation_m: 0.1
key_rotation_deg: 15.0
kinds: [room, lshape, corridor]
gt_max_edge_m: 0.05
gt_depth_max: 3.0
gt_ray_hw: [480, 640]      # visibility on 640 x 480 rays (one cast per frame more)
jpeg_quality: 92
noise_sigma: 1.5
exposure_spread: 0.08
pose_decimals: 6           # ScanNet's exporter: `%f`
depth_noise: 1.0           # Kinect v1 axial noise (Nguyen et al. 2012)
depth_holes: 0.02          # 2 % of pixels in blobs, plus edge shadows
