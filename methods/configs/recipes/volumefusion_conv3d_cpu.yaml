# The recipe of methods/checkpoints/volumefusion_conv3d_cpu.pt (volumefusion:conv3d),
# the 3D Conv ablation: no kernel rotation: volumefusion_cpu.yaml's recipe with this one architecture change.
#   reconbench train --config recipes/volumefusion_conv3d_cpu.yaml --out runs/vf_conv3d --threads 1
extends: recipes/volumefusion_cpu.yaml
checkpoint: volumefusion_conv3d_cpu.pt
config:
  stage2: {rotation: none}
