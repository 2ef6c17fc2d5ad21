"""The result row: one method on one scene, as metrics.json stores it and every report reads it.

`SceneRow` is built in one place (bench.runner.make_row) and stored flat (`to_dict`):
the fields below, then its `columns` (the metric columns of metrics.table: 3D keys as
they are, 2D keys once per depth source with metrics.table.DEPTH_PREFIX, the threshold
curve, and what the evaluation says about them: depth_from, l1_source, n_pred, ...).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

OK, FAILED = "ok", "failed"


@dataclass
class SceneRow:
    dataset: str
    scene: str
    method: str
    label: str  # what the tables print (a method may name its variant: `colmap (planesweep)`)
    protocol: str
    convention: str
    status: str = OK  # ok: scored (an empty reconstruction too); failed: the method or its input crashed
    error: str = ""  # why it failed
    empty: str = ""  # why it scored as an empty reconstruction ("" when it did not)
    external: bool = False  # scored from a folder of outside results (`reconbench score`), not run here
    device: str = ""
    frames: int | None = None
    key_frames: str = ""  # the frame selection every method of the run saw ("key frames 0.1 m / 15 deg", "all frames")
    split_scenes: int | None = None
    shard: str = "1/1"
    notes: str = ""
    seconds: float = math.nan
    peak_mb: float = math.nan
    gpu_peak_mb: float = math.nan
    columns: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = asdict(self)
        cols = d.pop("columns")
        return {**d, **{k: v for k, v in cols.items() if k not in d}}
