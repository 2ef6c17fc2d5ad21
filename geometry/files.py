"""Writing a file atomically: the one way every result, checkpoint and cache file of
reconbench reaches the disk.

The bytes go to a temp file beside the target, which is then renamed over it, so a crash
never leaves half a file, and a reader sees the old file or the new one. Every file gets
the same mode, that of a plain `open(path, "w")`: 0o666 less the process's umask (0644
under the usual umask 022). mkstemp alone would make it 0600, readable by its owner only.

It sits in geometry/, the floor of the layering, so that every package may use it.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# zlib level of the PNGs reconbench writes (depth maps of every frame, COLMAP's images):
# level 1 takes a third of PIL's default (6) for files a few per cent larger
PNG_COMPRESS_LEVEL = 1

# read once at import: os.umask can only be read by setting it, which is not thread-safe
FILE_MODE = 0o666 & ~_umask()


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], object]) -> Path:
    """write(binary file object) into a temp file beside `path` (its folder is created),
    then rename it over `path`, with mode FILE_MODE. The temp file is removed when
    `write` raises. Returns `path` as a Path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """UTF-8 text, atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))
