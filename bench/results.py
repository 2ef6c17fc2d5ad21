"""One writer per results folder: `check_writable_dir` proves --out can be written before
any work, and `RunLock` keeps a second run out of a folder a live run writes. What goes
into the folder (rows, artefacts, layout) is the results store's (store/).
"""
from __future__ import annotations

import json
import os
from pathlib import Path


# ---------------------------------------------------------------- one writer per results folder


def check_writable_dir(path: str | os.PathLike, what: str = "--out") -> Path:
    """Create the folder `path` if needed and prove that a file can be written there,
    before any work: a one-line ValueError when it is a file or cannot be written."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{what} {p} is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"{what} {p}: cannot create the folder ({e.strerror or e})") from None
    from geometry import files

    # one probe per process: DDP ranks check the same --out at once
    probe = p / f".reconbench-write-test.{os.getpid()}"
    try:
        files.atomic_write(probe, lambda f: None)  # the very way every result file is written
        probe.unlink()
    except OSError as e:
        raise ValueError(f"{what} {p} is not writable ({e.strerror or e})") from None
    return p


class ResultsLocked(ValueError):
    """Another live run writes the same scenes of this results folder."""


def _lock_name(shard: tuple[int, int]) -> str:
    return ".reconbench-run.lock" if tuple(shard) == (1, 1) else f".reconbench-run.shard-{shard[0]}-of-{shard[1]}.lock"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


class RunLock:
    """OUT/.reconbench-run.lock (a shard's: .reconbench-run.shard-K-of-N.lock) while a run
    writes there, so that a second run into the same folder stops at once with a clear
    message instead of doing all the work again. A whole run conflicts with any live lock,
    a shard with a whole run and with the same shard (shards of a job array share OUT).
    A lock whose process is gone (same host) is stale: it is removed with a warning."""

    def __init__(self, out: str | os.PathLike, shard: tuple[int, int] = (1, 1)):
        self.out = Path(out)
        self.shard = tuple(shard)
        self.path = self.out / _lock_name(self.shard)

    def _conflicts(self) -> list[Path]:
        if self.shard == (1, 1):
            return sorted(self.out.glob(".reconbench-run*.lock"))
        return [p for p in (self.out / _lock_name((1, 1)), self.path) if p.exists()]

    def _holder(self, path: Path) -> dict | None:
        """The live holder of `path`, or None after removing a stale lock."""
        import socket

        try:
            info = json.loads(path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            info = {}
        pid, host = info.get("pid"), info.get("host")
        if isinstance(pid, int) and host == socket.gethostname() and not _pid_alive(pid):
            import sys

            print(f"warning: removing the stale lock {path} (process {pid} is gone)", file=sys.stderr)
            path.unlink(missing_ok=True)
            return None
        return info

    def __enter__(self):
        import socket
        import sys
        import time

        for other in self._conflicts():
            info = self._holder(other)
            if info is not None:
                raise ResultsLocked(
                    f"{self.out} is in use by another reconbench run (pid {info.get('pid', '?')} on "
                    f"{info.get('host', '?')}, since {info.get('started', '?')}, lock {other.name}): wait for it "
                    f"to finish or pass another --out; delete {other} if no such run is going")
        payload = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "argv": sys.argv,
                              "started": time.strftime("%Y-%m-%d %H:%M:%S")})
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:  # taken between the check and now
            raise ResultsLocked(f"{self.out} is in use by another reconbench run (lock {self.path.name}); "
                                "wait for it to finish or pass another --out") from None
        with os.fdopen(fd, "w") as f:
            f.write(payload)
        return self

    def __exit__(self, *exc):
        self.path.unlink(missing_ok=True)
        return False
