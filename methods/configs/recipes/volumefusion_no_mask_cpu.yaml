# The recipe of methods/checkpoints/volumefusion_no_mask_cpu.pt (volumefusion:no-mask),
# without the overlap mask (Z~ embedded, not Z^): volumefusion_cpu.yaml's recipe with this one
# architecture change.
#   reconbench train --config recipes/volumefusion_no_mask_cpu.yaml --out runs/vf_no_mask --threads 1
extends: recipes/volumefusion_cpu.yaml
checkpoint: volumefusion_no_mask_cpu.pt
config:
  stage2: {use_mask: false}
