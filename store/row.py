"""The result row: one method on one scene, as metrics.json stores it and every report reads it.

`SceneRow` is made once per scene by the runner (bench.runner.run_scene), filled in as
the scene goes (resources, label, the evaluation's columns, or `fail`), and stored flat
(`to_dict`): the fields below, then its `columns` (the metric columns of metrics.table:
3D keys as they are, 2D keys once per depth source with metrics.table.DEPTH_PREFIX, the
threshold curve, and what the evaluation says about them: depth_from, l1_source, n_pred,
...). `from_dict` reads a stored row back, of this version or an older one (`upgrade`).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

OK, FAILED = "ok", "failed"

# columns a row may lack (an old one, a failed one): what they mean when absent
COLUMN_DEFAULTS = {"depth_from": "none", "l1_source": ""}


@dataclass
class SceneRow:
    dataset: str
    scene: str
    method: str
    label: str = ""  # what the tables print (a method may name its variant: `colmap (planesweep)`); "": the method
    protocol: str = ""
    convention: str = ""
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

    def __post_init__(self):
        self.label = self.label or self.method

    @property
    def ok(self) -> bool:
        return self.status == OK

    def fail(self, error: str, empty_columns: dict) -> SceneRow:
        """This row as a failure: it keeps its reason and counts in every mean as an empty
        reconstruction (`empty_columns`: the columns of one), never dropped."""
        self.status, self.error, self.columns = FAILED, error, dict(empty_columns)
        return self

    def to_dict(self) -> dict:
        d = asdict(self)
        cols = d.pop("columns")
        return {**d, **{k: v for k, v in cols.items() if k not in d}}

    @classmethod
    def from_dict(cls, row: dict) -> SceneRow:
        """A stored row (flat, as to_dict writes it, of any version) as a SceneRow; a
        one-line ValueError when it names no method or scene."""
        if not isinstance(row, dict) or "method" not in row or "scene" not in row:
            raise ValueError("no result row (expected a row with 'method' and 'scene')")
        row = upgrade(row)
        names = {f.name for f in fields(cls)} - {"columns"}
        known = {k: v for k, v in row.items() if k in names and v is not None}
        known.setdefault("dataset", "")
        columns = {**COLUMN_DEFAULTS, **{k: v for k, v in row.items() if k not in names}}
        return cls(**known, columns=columns)


def normalise(row: dict) -> dict:
    """A stored row as this version writes it: migrated, every field and default present."""
    return SceneRow.from_dict(row).to_dict()


def upgrade(row: dict) -> dict:
    """A row as this version names its columns, so that an old results folder reports the
    same numbers as before:
    - rows written before `depth_from` (they have `depth_source`) held the own depth's
      figures unprefixed (abs_rel, ..., n_valid); n_gt stays: the mesh metrics overwrote it there;
    - rows written before the own depth had one word (depth_from 'method', columns
      depth_abs_rel, ...) become depth_from 'own', own_abs_rel, ...;
    - failed rows written before failures were scored as empty get the empty scores.
    """
    from metrics.table import DEPTH_PREFIX, OWN, keys

    own = [*keys("2d")]
    stems = set(own) | {f"{k}_pooled" for k in own} | {"n_valid", "n_frames"}
    if "depth_source" in row and "depth_from" not in row:
        source = row["depth_source"]
        row = {(f"depth_{k}" if k in stems else k): v for k, v in row.items() if k != "depth_source"}
        row["depth_from"] = source
    if row.get("depth_from") == "method" or any(k.startswith("depth_") and k[6:] in stems for k in row):
        row = {(DEPTH_PREFIX[OWN] + k[6:] if k.startswith("depth_") and k[6:] in stems else k): v for k, v in row.items()}
        if row.get("depth_from") == "method":
            row["depth_from"] = OWN
    if row.get("status") == FAILED and "fscore" not in row and row.get("protocol") in ("atlas", "culled"):
        from metrics.mesh import empty_scores  # a failed row from before the policy: it counts as empty

        row = dict(empty_scores(row["protocol"]), **row)
    return row
