"""A learned method whose TSDF has no surface says why, and its empty row carries the reason."""
import torch

from bench.evaluate import EvalConfig, evaluate
from methods.learned import finish
from methods.volumetric.grid import VoxelGrid


def _finish(tsdf: torch.Tensor, count: torch.Tensor):
    grid = VoxelGrid((0.0, 0.0, 0.0), 0.1, tuple(tsdf.shape))
    return finish(grid, {"tsdf": tsdf, "count": count}, info={})


def test_a_tsdf_positive_everywhere_gives_an_empty_mesh_and_says_it_never_crosses_zero():
    recon = _finish(torch.full((6, 6, 6), 0.4), torch.ones(6, 6, 6))
    assert len(recon.mesh.faces) == 0
    assert recon.info["empty_reason"] == ("the predicted TSDF never crosses 0: its 216 observed voxels lie in "
                                          "[0.40, 0.40], 100% of them > 0")
    unseen = _finish(torch.full((6, 6, 6), 0.4), torch.zeros(6, 6, 6))
    assert unseen.info["empty_reason"] == "no voxel of the grid was observed by any view"
    # a plane crossing zero meshes, and nothing is said
    plane = torch.linspace(-1, 1, 6).view(1, 1, 6).expand(6, 6, 6).contiguous()
    assert "empty_reason" not in _finish(plane, torch.ones(6, 6, 6)).info


def test_the_empty_row_names_the_methods_reason(tiny_synthetic_scene):
    recon = _finish(torch.full((6, 6, 6), 0.4), torch.ones(6, 6, 6))
    ev = evaluate(recon, tiny_synthetic_scene.subset(range(3)), EvalConfig())
    assert ev.empty.startswith("empty mesh: the predicted TSDF never crosses 0") and ev.metrics["fscore"] == 0.0
