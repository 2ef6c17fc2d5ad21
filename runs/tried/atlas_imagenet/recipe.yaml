# Tried, not shipped (docs/models.md "ImageNet features": behind atlas_cpu.pt on synthetic val and wide
# val, level on the ScanNet-size rooms, ahead at 0.4 m spacing, and still no surface in real frames).
# Atlas on ImageNet features with a schedule long enough to use them (issue 31).
#   reconbench train --config runs/tried/atlas_imagenet/recipe.yaml --out runs/atlas_imagenet --threads 1
# runs/tried/atlas_pretrained_short ran this for 3 epochs from atlas_cpu.pt and stayed behind it on
# every synthetic column; this one runs 14 epochs with strong photometric augmentation (tone curve,
# vignetting, blur, sensor noise: real sensors are what the scratch Atlas never learned) and an EMA
# (over 5 600 steps a 0.999 average has forgotten the random FPN it started from).
# The 3D head starts from the shipped atlas_cpu.pt (its 2D extractor's tensors have no name in
# common with the pretrained one's, so none is copied); EfficientNet-Lite0 keeps ImageNet's
# BatchNorm statistics, its stem and stride-4 stage frozen, the rest at lr x encoder_lr_scale.
task: atlas
checkpoint: atlas_imagenet_cpu.pt  # the name it would ship under
stages:
  - name: imagenet-features
    base: volumefusion/cpu.yaml
    config:
      image: {feature_backbone: efficientnet_lite0}
      train: {init: methods/checkpoints/atlas_cpu.pt, epochs: 14, lr: 1.0e-3, lr_schedule: cosine, lr_min: 1.0e-5,
              warmup_steps: 100, ema_decay: 0.999, augment: true, photometric: strong, encoder_lr_scale: 0.1,
              checkpoint_minutes: 5.0}
