"""One way to average scene rows into a table's figures: every table uses it (the
leaderboard, the paper's tables, the confidence intervals, the report pages).

- Every scene of the table counts. An empty reconstruction's row holds the empty scores
  (P = R = F = 0, Acc = Comp at the protocol's cap, coverage 0), and so does a failed row
  (a crash: bench.runner scores it as the empty reconstruction, store.row.upgrade gives
  old failed rows those scores), so neither is dropped and neither needs a rule here.
- A metric undefined on a scene (NaN or infinite: AbsRel where a method has no depth, L1
  without a GT volume) is left out of that mean, and the cell says over how many of the
  method's scenes it is: `0.123 (7/8)`.
- The best value of a column is bold only among the methods with an ok row on every
  scene of the table (`ranked`): a method that crashed on a hard scene is not ranked.

RULE says this under every table.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from store.row import OK

RULE = ("Means over every scene of the table: a failed scene (a crash) counts as an empty reconstruction "
        "(Prec = Recall = F-score = 0, Acc = Comp at the protocol's cap, Cov 0), as an empty output does; a metric "
        "undefined on a scene (e.g. AbsRel without depth) is left out of its mean and the cell says over how many "
        "of the method's scenes it is, `0.123 (7/8)`; bold: the best among the methods with an ok row on every "
        "scene of the table.")


@dataclass(frozen=True)
class Mean:
    """A table's figure: the mean over the scenes where the metric is defined."""
    value: float  # NaN when it is defined on no scene
    scenes: int  # scenes it is the mean over
    of: int  # the method's scenes in the table

    def cell(self, fmt: Callable[[float], str]) -> str:
        text = fmt(self.value)
        return text if self.scenes in (0, self.of) else f"{text} ({self.scenes}/{self.of})"


def defined(values) -> np.ndarray:
    """Per-scene values as float64, the undefined ones (NaN, +-inf) as NaN."""
    v = pd.to_numeric(pd.Series(values), errors="coerce").to_numpy(dtype=np.float64)
    return np.where(np.isfinite(v), v, np.nan)


def scene_mean(values) -> Mean:
    """The mean over the scenes where a metric is defined (one value per scene row)."""
    v = defined(values)
    ok = ~np.isnan(v)
    return Mean(float(v[ok].mean()) if ok.any() else float("nan"), int(ok.sum()), len(v))


def bootstrap_ci(values, samples: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of scene_mean (over the defined scenes): (low, high); NaN for none."""
    v = defined(values)
    v = v[~np.isnan(v)]
    if len(v) == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), size=(samples, len(v)))].mean(axis=1)
    a = (1 - level) / 2
    return float(np.quantile(means, a)), float(np.quantile(means, 1 - a))


def ranked(rows: pd.DataFrame, by: str = "method") -> set:
    """The methods (values of column `by`) of one table's scene rows with an ok row on
    every scene of the table: only those are ranked."""
    if rows.empty:
        return set()
    scenes = rows["scene"].nunique()
    ok = rows[rows["status"] == OK].groupby(by)["scene"].nunique()
    return set(ok[ok == scenes].index)


def best(values: dict, ranked_methods: set, higher_is_better: bool) -> float | None:
    """The best defined value among the ranked methods' (method -> value), None when none has one."""
    finite = [v for m, v in values.items() if m in ranked_methods and v is not None and np.isfinite(v)]
    if not finite:
        return None
    return max(finite) if higher_is_better else min(finite)
