"""The built-in synthetic benchmark: procedural rooms rendered by raycasting.

World frame: metres, z up (gravity along -z), floor at z = 0, as ScanNet's meshes;
cameras in OpenCV axes. See docs/synthetic.md.
"""
from bench.synthetic.config import SyntheticConfig, load_synthetic_config, scene_name, scene_seed
from bench.synthetic.layout import KINDS, SyntheticRoom, make_room
from bench.synthetic.render import render_frame
from bench.synthetic.scene import SceneRecipe, default_intrinsics, make_scene, scene_recipe
from bench.synthetic.trajectory import camera_path
from bench.synthetic.writer import default_data_dir, ensure_split, generate_split, write_scene

__all__ = [
    "KINDS",
    "SceneRecipe",
    "SyntheticConfig",
    "SyntheticRoom",
    "camera_path",
    "default_data_dir",
    "default_intrinsics",
    "ensure_split",
    "generate_split",
    "load_synthetic_config",
    "make_room",
    "make_scene",
    "render_frame",
    "scene_name",
    "scene_recipe",
    "scene_seed",
    "write_scene",
]
