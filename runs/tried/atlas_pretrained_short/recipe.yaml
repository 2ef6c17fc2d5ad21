# Tried, not shipped (docs/models.md "ImageNet features"): Atlas on ImageNet features
# (issue 31; docs/models.md "ImageNet features").
#   reconbench train --config runs/tried/atlas_pretrained_short/recipe.yaml --out runs/atlas_pretrained_short --threads 1
# The 3D head starts from the shipped atlas_cpu.pt (its 2D extractor's tensors have no name in
# common with the pretrained one's, so none is copied); EfficientNet-Lite0 keeps ImageNet's
# BatchNorm statistics, its stem and stride-4 stage frozen, the rest at lr x encoder_lr_scale;
# the FPN and the head train at lr. No EMA: in a run of 1 200 steps a 0.999 average would
# still hold a third of the random FPN it started from.
task: atlas
checkpoint: atlas_pretrained_cpu.pt  # the name it would ship under
stages:
  - name: imagenet-features
    base: volumefusion/cpu.yaml
    config:
      image: {feature_backbone: efficientnet_lite0}
      train: {init: methods/checkpoints/atlas_cpu.pt, epochs: 3, lr: 1.0e-3, lr_schedule: cosine, lr_min: 1.0e-5,
              warmup_steps: 50, augment: true, encoder_lr_scale: 0.1, checkpoint_minutes: 5.0}
