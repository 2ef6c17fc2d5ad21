"""Parallax stage 1 can see: how far a 10 % depth change moves a match, in feature pixels.

    reconbench perf parallax --dataset synthetic --split val --scenes 4
    reconbench perf parallax --dataset 7scenes --root ../shared/data/7scenes-sample --split all --stride 5

For every reference frame with both neighbours (Stage1Config.neighbours) and every pixel
with GT depth z at the feature resolution, the point at z and the point at 1.1 z are
projected into each neighbour; the larger of the two shifts is the pixel's parallax. A
cost volume cannot tell depths apart whose matches move by much less than a feature
pixel. Also prints the key-frame spacing (neighbour baseline and rotation).
"""
from __future__ import annotations

DEPTH_STEP = 1.10  # the depth change whose parallax is measured (10 %)
RESOLVABLE_PX = 0.1  # a shift of this many feature pixels or more counts as resolvable


def add_arguments(p) -> None:
    p.add_argument("--dataset", default="synthetic")
    p.add_argument("--root", default=None)
    p.add_argument("--split", default="val")
    p.add_argument("--scenes", type=int, default=4, help="scenes to measure (0 = all)")
    p.add_argument("--stride", type=int, default=1, help="every k-th frame (the key-frame spacing)")
    p.add_argument("--config", default="volumefusion/cpu.yaml", help="the stage-1 input size and neighbours")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")


def main(args) -> int:
    import numpy as np

    from bench.datasets import open_dataset
    from geometry.camera import backproject_depth, invert_pose, project_points, reproject_depth, scale_intrinsics
    from geometry.frame_selection import rotation_angle
    from methods.config import load_config
    from methods.volumefusion.config import VolumeFusionConfig

    s1 = load_config(VolumeFusionConfig, args.config, args.overrides).stage1
    hw = (s1.image_height // s1.feature_stride, s1.image_width // s1.feature_stride)
    kwargs = {"split": args.split, "stride": args.stride}
    if args.root:
        kwargs["root"] = args.root
    ds = open_dataset(args.dataset, **kwargs)
    names = list(ds.scene_names)[: args.scenes or None]
    shifts, baselines, angles = [], [], []
    for name in names:
        scene = ds.load_scene(name)
        K = scale_intrinsics(scene.K_color, scene.color_hw, hw)
        for n in range(len(scene)):
            nbrs = [n + o for o in s1.neighbours]
            if not all(0 <= i < len(scene) for i in nbrs):
                continue
            frame = scene.frame(n)
            depth = reproject_depth(frame.depth, frame.K_depth, K, hw)
            if not (depth > 0).any():
                continue
            pts = backproject_depth(depth, K)  # reference camera, N x 3
            per_nbr = []
            for i in nbrs:
                ref_to_src = invert_pose(scene.poses[i]) @ scene.poses[n]
                uv0, _ = project_points(pts, K, ref_to_src)
                uv1, _ = project_points(pts * DEPTH_STEP, K, ref_to_src)
                per_nbr.append(np.linalg.norm(uv1 - uv0, axis=1))
                rel = ref_to_src[:3, :3]
                baselines.append(float(np.linalg.norm(ref_to_src[:3, 3])))
                angles.append(float(np.degrees(rotation_angle(np.eye(3), rel))))
            shifts.append(np.max(per_nbr, axis=0))
    if not shifts:
        print("no reference frame with both neighbours and GT depth")
        return 1
    px = np.concatenate(shifts)
    print(f"{args.dataset} {args.split}: {len(names)} scenes, stride {args.stride}; stage-1 input "
          f"{s1.image_height}x{s1.image_width}, features {hw[0]}x{hw[1]}, neighbours {list(s1.neighbours)}")
    print(f"parallax of a {round((DEPTH_STEP - 1) * 100)} % depth change (feature px, max over the neighbours): "
          f"median {np.median(px):.3f}, p10 {np.percentile(px, 10):.3f}, p90 {np.percentile(px, 90):.3f}; "
          f">= {RESOLVABLE_PX} px: {np.mean(px >= RESOLVABLE_PX) * 100:.1f} % of {px.size} pixels")
    print(f"key-frame spacing: baseline median {np.median(baselines):.3f} m (p10 {np.percentile(baselines, 10):.3f}, "
          f"p90 {np.percentile(baselines, 90):.3f}), rotation median {np.median(angles):.1f} deg")
    return 0
