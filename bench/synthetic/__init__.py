"""The built-in synthetic benchmark: procedural rooms rendered by raycasting."""
from bench.synthetic.scene import SyntheticRoom, make_room, make_scene, camera_path, render_frame

__all__ = ["SyntheticRoom", "make_room", "make_scene", "camera_path", "render_frame"]
