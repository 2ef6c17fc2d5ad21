"""Metrics: pure functions over arrays, meshes and volumes (supplement, section B).

- metrics.depth: depth_metrics, SceneDepth, scene_depth, evaluate_depth_maps (2D, per frame and per scene)
- metrics.mesh: point_metrics, mesh_metrics with the `atlas` and `culled` protocols
- metrics.tsdf: tsdf_l1, empty_l1, align_to_grid
- metrics.aggregate: scene_mean, dataset_mean, pooled_mean
- metrics.fixtures: analytic cases with hand-derived values (the conformance kit)

Reads no dataset files; imports geometry/ and nothing else of ours.
"""
