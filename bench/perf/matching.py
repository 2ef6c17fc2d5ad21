"""The matching signal of 2D features, before any network is trained on them.

    reconbench perf matching --dataset 7scenes --root ../shared/data/7scenes-sample --split all
    reconbench perf matching --dataset synthetic --split val --scenes 4
    reconbench perf matching ... --features rgb,lite0-imagenet --checkpoint methods/checkpoints/vf_stage1_cpu.pt

A winner-take-all plane sweep over each set of features alone: for every reference frame, the
two nearest frames at least --min-baseline away (one before, one after), cosine similarity of
the reference's features with each neighbour's sampled at the pixel's projection on each of
--planes inverse-depth planes, averaged over the neighbours; the best plane is the pixel's depth.
Printed: the share of pixels with sensor depth whose depth is within 10 % of it. A cost volume
cannot find what its features do not match; a network's hourglass adds context on top, so this
is the signal it starts from, not its output.

Feature sets: `rgb` (raw 3x3 colour patches at the feature stride), `lite0-random` /
`lite0-imagenet` (EfficientNet-Lite0's stride-4 map, 24 channels, untrained / ImageNet),
`lite0-imagenet-4+8` (strides 4 and 8 upsampled, 64 channels), and with --checkpoint the 2D
extractor of a VolumeFusion stage-1 or full checkpoint.
"""
from __future__ import annotations

GOOD_REL_ERROR = 0.10  # a pixel's WTA depth within 10 % of the sensor's counts as matched
FEATURE_SETS = ("rgb", "lite0-random", "lite0-imagenet", "lite0-imagenet-4+8")


def add_arguments(p) -> None:
    p.add_argument("--dataset", default="synthetic")
    p.add_argument("--root", default=None)
    p.add_argument("--split", default="val")
    p.add_argument("--scenes", type=int, default=2, help="scenes to measure (0 = all)")
    p.add_argument("--references", type=int, default=12, help="reference frames per scene, evenly spread")
    p.add_argument("--features", default=",".join(FEATURE_SETS), help=f"comma-separated of {', '.join(FEATURE_SETS)}")
    p.add_argument("--checkpoint", action="append", default=[], help="also a stage-1 / volumefusion checkpoint's extractor")
    p.add_argument("--size", default="256x384", help="input H x W")
    p.add_argument("--stride", type=int, default=4, help="feature stride")
    p.add_argument("--planes", type=int, default=64, help="inverse-depth planes")
    p.add_argument("--z-min", type=float, default=0.5)
    p.add_argument("--z-max", type=float, default=6.0)
    p.add_argument("--min-baseline", type=float, default=0.08, help="metres between a reference and a neighbour")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")


def _extractors(names: list[str], checkpoints: list[str], stride: int) -> dict:
    """name -> callable(B x 3 x H x W in [0, 1]) -> B x C x H/stride x W/stride."""
    import torch
    import torch.nn.functional as F

    out = {}
    for name in names:
        if name == "rgb":
            def rgb(x, s=stride):
                small = F.interpolate(x, scale_factor=1 / s, mode="area")
                return F.unfold(F.pad(small, (1, 1, 1, 1), mode="replicate"), 3).unflatten(-1, small.shape[-2:])
            out[name] = rgb
        elif name.startswith("lite0-"):
            out[name] = _lite0(pretrained=name != "lite0-random", fpn_8=name.endswith("4+8"))
        else:
            raise ValueError(f"--features: unknown feature set {name!r} (one of {', '.join(FEATURE_SETS)})")
    for path in checkpoints:
        out[f"checkpoint:{path}"] = _checkpoint_extractor(path)
    for f in out.values():
        if isinstance(f, torch.nn.Module):
            f.eval()
    return out


def _lite0(pretrained: bool, fpn_8: bool):
    """EfficientNet-Lite0's own stride-4 map (and the stride-8 one upsampled): no FPN, whose
    weights would be untrained."""
    import torch
    import torch.nn.functional as F

    from methods.volumetric.pretrained import PretrainedFeatureExtractor

    torch.manual_seed(0)
    net = PretrainedFeatureExtractor(channels=8, stride=4, top_stride=8 if fpn_8 else 4, pretrained=pretrained).eval()

    def encode(x):
        h, w = x.shape[-2:]
        maps = net.encoder_maps(x)
        if not fpn_8:
            return maps[4][..., : h // 4, : w // 4]
        up = F.interpolate(maps[8], size=maps[4].shape[-2:], mode="bilinear", align_corners=False)
        return torch.cat([maps[4], up], 1)[..., : h // 4, : w // 4]
    return encode


def _checkpoint_extractor(path: str):
    from methods.checkpoint import load_checkpoint
    from methods.volumetric.features import FeatureExtractor

    ckpt = load_checkpoint(path)
    s1 = ckpt["config"].get("stage1", ckpt["config"])
    fe = FeatureExtractor(s1["feature_channels"], s1["feature_stride"], s1.get("norm", "group"))
    prefix = next(p for p in ("features.", "stage1.features.") if any(k.startswith(p) for k in ckpt["model"]))
    fe.load_state_dict({k[len(prefix):]: v for k, v in ckpt["model"].items() if k.startswith(prefix)})
    return fe


def _neighbours(poses, n: int, min_baseline: float) -> list[int]:
    """The nearest frame on each side of n at least min_baseline away (by camera centre)."""
    import numpy as np

    out = []
    for step in (-1, 1):
        i = n + step
        while 0 <= i < len(poses):
            if np.linalg.norm(poses[i][:3, 3] - poses[n][:3, 3]) >= min_baseline:
                out.append(i)
                break
            i += step
    return out


def wta_depth(ref_feat, src_feats, K_feat, ref_to_srcs, depths):
    """Winner-take-all depth (h x w) over `depths` by the mean cosine similarity with each
    source's features (C x h x w each) warped onto the reference's planes (zero outside a
    source's image or behind it)."""
    import torch
    import torch.nn.functional as F

    from geometry.depth_planes import warp_to_planes

    ref = F.normalize(ref_feat, dim=0)[:, None]  # C x 1 x h x w
    score = torch.zeros(len(depths), *ref_feat.shape[-2:])
    for src, T in zip(src_feats, ref_to_srcs):
        warped = warp_to_planes(F.normalize(src, dim=0)[None], K_feat, K_feat, T[None], depths)[0]  # C x D x h x w
        score += (warped * ref).sum(0)
    return depths[score.argmax(0)]


def _scene_references(scene, count: int, min_baseline: float):
    import numpy as np

    usable = [n for n in range(len(scene)) if len(_neighbours(scene.poses, n, min_baseline)) == 2]
    if not usable:
        return []
    picks = np.unique(np.linspace(0, len(usable) - 1, min(count, len(usable))).round().astype(int))
    return [(usable[i], _neighbours(scene.poses, usable[i], min_baseline)) for i in picks]


def main(args) -> int:
    import numpy as np
    import torch

    from bench.datasets import open_dataset
    from geometry.camera import invert_pose, reproject_depth, scale_intrinsics

    if args.threads:
        torch.set_num_threads(args.threads)
    H, W = (int(x) for x in args.size.lower().split("x"))
    hw = (H // args.stride, W // args.stride)
    extractors = _extractors([f for f in args.features.split(",") if f], args.checkpoint, args.stride)
    # evenly spaced in inverse depth between z_min and z_max
    depths = 1 / torch.linspace(1 / args.z_max, 1 / args.z_min, args.planes)
    kwargs = {"split": args.split, **({"root": args.root} if args.root else {})}
    ds = open_dataset(args.dataset, **kwargs)
    good = {name: [0, 0] for name in extractors}
    for name in list(ds.scene_names)[: args.scenes or None]:
        scene = ds.load_scene(name)
        for n, nbrs in _scene_references(scene, args.references, args.min_baseline):
            frames = [scene.frame(i) for i in [n, *nbrs]]
            imgs = torch.stack([torch.from_numpy(np.array(f.color_at((H, W))[0])).permute(2, 0, 1).float() / 255 for f in frames])
            K_feat = torch.tensor(scale_intrinsics(frames[0].K_color, frames[0].color.shape[:2], hw), dtype=torch.float32)
            gt = reproject_depth(frames[0].depth, frames[0].K_depth, K_feat.double().numpy(), hw)
            valid = (gt > args.z_min) & (gt < args.z_max)
            T = [torch.tensor(invert_pose(scene.poses[i]) @ scene.poses[n], dtype=torch.float32) for i in nbrs]
            for fname, extract in extractors.items():
                with torch.no_grad():
                    feats = extract(imgs)
                d = wta_depth(feats[0], feats[1:], K_feat, T, depths).numpy()
                good[fname][0] += int((np.abs(d - gt)[valid] <= GOOD_REL_ERROR * gt[valid]).sum())
                good[fname][1] += int(valid.sum())
    print(f"share of pixels within {GOOD_REL_ERROR:.0%} of the sensor depth (WTA over {args.planes} planes, "
          f"{args.size} input, stride {args.stride}, neighbours >= {args.min_baseline} m)")
    for fname, (ok, total) in good.items():
        print(f"  {fname:<48} {ok / max(total, 1):.3f}  ({total} pixels)")
    return 0
