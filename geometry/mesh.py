"""What "empty mesh" means, once for every package: no mesh, or one without faces.

A method with no surface may return either (methods.planesweep_tsdf and methods.colmap return
None, the learned methods the marching-cubes mesh, faceless when nothing crossed 0); the
evaluation, the metrics and the renderers treat both alike through `is_empty_mesh`.
"""
from __future__ import annotations


def is_empty_mesh(mesh) -> bool:
    """True for None and for a mesh (anything with `faces`) that has no faces."""
    return mesh is None or len(getattr(mesh, "faces", ())) == 0


def is_point_cloud(surface) -> bool:
    """True for a point cloud with points (trimesh.PointCloud: vertices, no faces), as an
    outside result may be (reconbench score)."""
    return surface is not None and not hasattr(surface, "faces") and len(getattr(surface, "vertices", ())) > 0


def is_empty_surface(surface) -> bool:
    """Neither a mesh with faces nor a point cloud with points."""
    return is_empty_mesh(surface) and not is_point_cloud(surface)
