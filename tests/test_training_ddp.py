"""DDP: `torchrun --nproc_per_node=2 -m bench train` on CPU (gloo) keeps the replicas equal."""
import json
import os
import subprocess
import sys

import pytest

from helpers import TINY_STAGE1 as TINY

pytest.importorskip("torch.distributed")


def test_two_cpu_processes_end_with_identical_weights(tmp_path):
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", "-m", "bench",
           "train", "--method", "volumefusion-stage1", "--dataset", "synthetic-memory", "--scenes", "1",
           "--max-frames", "6", "--out", str(out), "--max-steps", "3", "--no-progress", "--threads", "1"]
    for s in TINY:
        cmd += ["--set", s]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    res = subprocess.run(cmd, cwd=os.path.dirname(os.path.dirname(__file__)), env=env, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[:4000])
    digests = json.loads((out / "ddp_replicas.json").read_text())["digests"]
    assert len(digests) == 2 and digests[0] == digests[1]
    # 4 triplets shared by 2 ranks: each epoch is 2 steps of 2 samples (one per rank)
    rows = (out / "log.csv").read_text().splitlines()
    assert rows[-1].split(",")[1] == "3"
