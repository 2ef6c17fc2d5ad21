"""Stage-1 training throughput: samples/s of forward + backward + Adam step.

    reconbench perf train-stage1 --config volumefusion/cpu.yaml --threads 2 --steps 20
"""
from __future__ import annotations

import time


def add_arguments(p) -> None:
    p.add_argument("--config", default="volumefusion/cpu.yaml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--steps", type=int, default=20, help="timed steps (after 2 warm-up steps)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", default="fp32,auto",
                   help="comma-separated precisions to time (fp32, bf16, fp16, auto); default %(default)s")


def main(args) -> int:
    import torch

    from methods.config import load_config
    from bench.synthetic import make_scene
    from bench.training.data import TripletDataset
    from bench.training.stage1_task import Stage1Task
    from methods.precision import autocast, resolve_precision
    from methods.volumefusion.config import VolumeFusionConfig

    torch.set_num_threads(args.threads)
    cfg = load_config(VolumeFusionConfig, args.config, args.overrides)
    s1 = cfg.stage1
    ds = TripletDataset([make_scene(seed=0, n_frames=6, hw=(s1.image_height, s1.image_width))], s1)
    bs = cfg.train.batch_size
    task = Stage1Task()
    samples = [ds[i % len(ds)] for i in range(bs)]
    batch = {k: torch.stack([s[k] for s in samples]).to(args.device) for k in samples[0]}
    print(f"stage-1 training, {args.config} ({s1.image_height}x{s1.image_width}, D={s1.depth_planes}, "
          f"C={s1.feature_channels}), batch {bs}, {args.device}, {args.threads} threads")
    for requested in args.precision.split(","):
        precision = resolve_precision(requested.strip(), args.device)
        torch.manual_seed(cfg.train.seed)
        model = task.build_model(cfg).to(args.device)
        opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr)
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
        n = args.steps * bs
        print(f"  {precision}: {n / wall:.3f} samples/s ({wall / args.steps * 1000:.0f} ms/step wall, "
              f"{cpu / args.steps * 1000:.0f} ms/step CPU); loss step 1 {losses[0]:.4f}, last {losses[-1]:.4f}")
    return 0
