# The recipe of methods/checkpoints/volumefusion_no_depth_cpu.pt (volumefusion:no-depth),
# without the depth embedding channel: volumefusion_cpu.yaml's recipe with this one architecture change.
#   reconbench train --config recipes/volumefusion_no_depth_cpu.yaml --out runs/vf_no_depth --threads 1
extends: recipes/volumefusion_cpu.yaml
checkpoint: volumefusion_no_depth_cpu.pt
config:
  stage2: {use_depth: false}
