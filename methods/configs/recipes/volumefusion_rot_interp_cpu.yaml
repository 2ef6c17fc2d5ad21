# The recipe of methods/checkpoints/volumefusion_rot_interp_cpu.pt (volumefusion:rot-interp),
# the Rot interp ablation: kernels rotated by interpolation: volumefusion_cpu.yaml's recipe with this one architecture change.
#   reconbench train --config recipes/volumefusion_rot_interp_cpu.yaml --out runs/vf_rot_interp --threads 1
extends: recipes/volumefusion_cpu.yaml
checkpoint: volumefusion_rot_interp_cpu.pt
config:
  stage2: {rotation: interp}
