"""The one --device reaches the GT preparation and the atlas protocol's re-fusion
(no CUDA needed: both are replaced by recorders)."""
from bench.runner import run_benchmark
from helpers import GTMesh, PlaneDataset


def test_the_run_device_reaches_gt_preparation_and_the_atlas_trim(tmp_path, monkeypatch):
    import bench.evaluate
    import bench.gt

    seen = {}

    def attach_gt(scene, cache_dir, voxel_size=0.04, device="cpu", **kw):
        seen["gt"] = device
        return scene

    class Trim:  # the atlas trim's re-fusion, streamed by the evaluation's frame loop
        def __init__(self, mesh):
            self.trimmed = mesh

        def add(self, depth, K, cam_to_world):
            pass

        def mesh(self):
            return self.trimmed

    def refusion(mesh, protocol, device="cpu"):
        seen["trim"] = device
        return Trim(mesh)

    monkeypatch.setattr(bench.gt, "attach_gt", attach_gt)
    monkeypatch.setattr(bench.evaluate, "atlas_refusion", refusion)
    row = run_benchmark(PlaneDataset(), [GTMesh()], tmp_path, progress=False, device="cuda:7").rows[0]
    assert row["status"] == "ok", row["error"]
    assert seen == {"gt": "cuda:7", "trim": "cuda:7"}
