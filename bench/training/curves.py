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


def loss_curves(rows: list[dict]) -> list[tuple[str, str, str]]:
    """(log.csv column, legend, line style) of each curve: train and validation loss, and
    each source of a mixed validation split (Trainer.validate: val_<source>_loss), dashed."""
    sources = [k for k in rows[0] if k.startswith("val_") and k.endswith("_loss") and k != "val_loss"] if rows else []
    return [("train_loss", "train", "-"), ("val_loss", "validation", "-")] + [
        (k, f"validation, {k[len('val_'):-len('_loss')]}", "--") for k in sources]


def plot_curves(path: Path, rows: list[dict]) -> None:
    """Train and validation loss per epoch (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [float(r["epoch"]) for r in rows]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for key, label, style in loss_curves(rows):
        ys = [float(r[key]) if r.get(key) not in (None, "", "nan") else math.nan for r in rows]
        ax.plot(ep, ys, marker="o", linestyle=style, label=label)
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
