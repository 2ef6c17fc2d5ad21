"""Cameras, frames, scenes, TSDF volumes, meshing and raycast rendering.

The floor of the house: imports numpy, torch, open3d, trimesh, scipy, scikit-image and
nothing else of ours.
"""
