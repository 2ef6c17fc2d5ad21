"""The log of a training run: log.csv (one row per epoch, every key any row has) and
curves.png (train and validation loss per epoch), both written atomically."""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from geometry.files import atomic_write_bytes


def write_csv(path: Path, rows: list[dict]) -> None:
    fields: list[str] = []
    for r in rows:
        fields += [k for k in r if k not in fields]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    w.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


def read_csv(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_curves(path: Path, rows: list[dict]) -> None:
    """Train and validation loss per epoch (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [float(r["epoch"]) for r in rows]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for key, label in (("train_loss", "train"), ("val_loss", "validation")):
        ys = [float(r[key]) if r.get(key) not in (None, "", "nan") else math.nan for r in rows]
        ax.plot(ep, ys, marker="o", label=label)
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
