# Wider synthetic training data (issue 22.4): per-scene key-frame spacing, large open-plan
# rooms, flat low-texture materials, several cameras and depth sensors, so that a network
# trained on it meets other spacings, sensors and room sizes. Only what differs from
# SyntheticConfig's defaults (bench/synthetic/config.py). `reconbench train/run/prepare
# --synthetic-config synthetic/wide.yaml` generate it into <data-dir>/synthetic-wide,
# never mixed with the default benchmark; or write a split anywhere:
#   reconbench synth --config synthetic/wide.yaml --split val --out DIR
train_scenes: 40
val_scenes: 6
test_scenes: 4
kinds: [room, openplan, lshape, openplan, corridor]   # cycled: 40 % open-plan rooms (views to 6-7 m)
key_translation_range_m: [0.05, 0.4]   # each scene's key-frame spacing, log-uniform (ScanNet's rule: 0.1)
key_rotation_range_deg: [7.5, 30.0]    # ... and its turn (ScanNet's rule: 15)
low_texture: 0.25                      # a quarter of a scene's materials become flat paint
cameras:                               # one per scene; `scale` renders it smaller, same FOV and aspect
  - {name: scannet, color_hw: [968, 1296], depth_hw: [480, 640], fx_px: 1170.0, scale: 0.5}  # hfov 58.0
  - {name: kinect, color_hw: [480, 640], depth_hw: [480, 640], fx_px: 585.0}  # 7-Scenes' Kinect v1, hfov 57.4
  - {name: vga540, color_hw: [360, 540], depth_hw: [180, 270], hfov_deg: 57.0}
  - {name: wide, color_hw: [480, 640], depth_hw: [240, 320], hfov_deg: 72.0}
depth_models: {exact: 0.3, kinect: 0.4, tof: 0.3}
depth_noise: 1.0                       # the kinect model's: Kinect v1 axial noise (Nguyen et al. 2012)
depth_holes: 0.02                      # ... 2 % of pixels in blobs, plus edge shadows
