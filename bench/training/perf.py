"""Training throughput: samples/s of forward + backward + Adam step, per precision.

    reconbench perf train --method volumefusion-stage1 --config volumefusion/cpu.yaml --threads 1
    reconbench perf train --method volumefusion --set "train.freeze=[stage1]" --threads 1
    reconbench perf train --method atlas --set "train.freeze=[features]" --threads 1

One synthetic room in memory; the same batch every step, so a frozen stage's cache
(train.freeze) is warm after the warm-up steps, as it is after a run's first epoch.
"""
from __future__ import annotations

import time

N_FRAMES = 24  # frames of the perf room: enough for stage 2's views_per_volume references


def add_arguments(p) -> None:
    p.add_argument("--method", default="volumefusion-stage1", help="training task (volumefusion-stage1, volumefusion, atlas)")
    p.add_argument("--config", default="volumefusion/cpu.yaml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--steps", type=int, default=20, help="timed steps (after 2 warm-up steps)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", default="fp32,auto",
                   help="comma-separated precisions to time (fp32, bf16, fp16, auto); default %(default)s")


def _batch(task_name: str, cfg):
    """One training batch of the perf room, as the loop's default collate makes it."""
    import torch

    from bench.synthetic import make_scene

    from bench.training.volume_data import sample_parts

    image, _, stereo = sample_parts(cfg)
    scene = make_scene(seed=0, n_frames=N_FRAMES, hw=(image.image_height, image.image_width))
    if task_name == "volumefusion-stage1":
        from bench.training.data import TripletDataset

        ds = TripletDataset([scene], stereo)
    else:
        from bench.training.volume_data import VolumeDataset

        ds = VolumeDataset([scene], cfg, samples_per_scene=1)
    samples = [ds[i % len(ds)] for i in range(cfg.train.batch_size)]
    return torch.utils.data.default_collate(samples)


def main(args) -> int:
    import torch

    from bench.training import get_task
    from bench.training.loop import _to_device, freeze_modules
    from methods.config import load_config
    from methods.precision import autocast, resolve_precision

    torch.set_num_threads(args.threads)
    cfg = load_config(get_task(args.method).config_cls, args.config, args.overrides)
    from bench.training.volume_data import sample_parts

    image, volume, stereo = sample_parts(cfg)
    batch = _to_device(_batch(args.method, cfg), args.device)
    what = f"{image.image_height}x{image.image_width}, " + (f"D={stereo.depth_planes}, " if stereo else "") + f"C={image.feature_channels}"
    if args.method != "volumefusion-stage1":
        what += f", crop {'x'.join(map(str, volume.train_volume))} at {volume.voxel_size * 100:g} cm, {volume.views_per_volume} views"
    frozen = f", frozen {', '.join(cfg.train.freeze)}" if cfg.train.freeze else ""
    print(f"{args.method} training, {args.config} ({what}{frozen}), batch {cfg.train.batch_size}, {args.device}, "
          f"{args.threads} threads")
    for requested in args.precision.split(","):
        precision = resolve_precision(requested.strip(), args.device)
        torch.manual_seed(cfg.train.seed)
        task = get_task(args.method)  # a fresh frozen-stage cache per precision
        model = task.build_model(cfg).to(args.device)
        freeze_modules(model, cfg.train.freeze)
        opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.train.lr)
        losses = []

        def step():
            with autocast(args.device, precision):
                loss, _ = task.compute_loss(model, batch, cfg)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))

        for _ in range(2):
            step()
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(args.steps):
            step()
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        n = args.steps * cfg.train.batch_size
        print(f"  {precision}: {n / wall:.3f} samples/s ({wall / args.steps * 1000:.0f} ms/step wall, "
              f"{cpu / args.steps * 1000:.0f} ms/step CPU); loss step 1 {losses[0]:.4f}, last {losses[-1]:.4f}")
    return 0
