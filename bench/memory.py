"""Peak memory of one block of work (a method's `reconstruct`), whatever ran before it.

On Linux the kernel keeps the process's resident high-water mark (VmHWM in
/proc/self/status) and resets it to the current resident size when "5" is written to
/proc/self/clear_refs. Before the block, memory that earlier work freed but the allocator
still holds is handed back (gc.collect, then glibc's malloc_trim), so that the block's
own allocations cannot hide in it; then the mark is reset, and after the block it is read:
`peak_mb` = VmHWM - resident size at the start, exact (no sampling). Elsewhere (or where
clear_refs cannot be written) a thread samples the resident size every 10 ms, as before.
On CUDA, `gpu_peak_mb` is torch's peak allocated memory over the block, reset at its start.
"""
from __future__ import annotations

import ctypes
import gc
import os
import threading

_STATUS = "/proc/self/status"
_CLEAR_REFS = "/proc/self/clear_refs"


def _status_mb(field: str) -> float | None:
    try:
        with open(_STATUS) as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024  # kB
    except (OSError, ValueError, IndexError):
        return None
    return None


def _trim_heap() -> None:
    """Give memory freed by earlier work back to the OS (glibc's malloc_trim; a no-op elsewhere)."""
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _reset_high_water_mark() -> bool:
    try:
        with open(_CLEAR_REFS, "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


class PeakMemory:
    """Context manager: `peak_mb` (MB the block's resident memory rose above its start, the
    high-water mark), `high_water_mb` (that mark itself) and, on CUDA, `gpu_peak_mb`; `how`
    says which way it was measured (`vmhwm` or `sampled`)."""

    def __init__(self, device: str = "cpu", interval_s: float = 0.01):
        self.device = device
        self.interval_s = interval_s
        self.peak_mb = self.high_water_mb = float("nan")
        self.gpu_peak_mb = float("nan")
        self.how = ""
        self._page = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096

    def _rss_mb(self) -> float:
        rss = _status_mb("VmRSS")
        if rss is not None:
            return rss
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux

    def _sample(self):
        while not self._stop.wait(self.interval_s):
            self._max = max(self._max, self._rss_mb())

    def __enter__(self):
        _trim_heap()
        self._hwm = _reset_high_water_mark() and _status_mb("VmHWM") is not None
        self._base = self._rss_mb()
        self._max = self._base
        self._thread = None
        if not self._hwm:
            self._stop = threading.Event()
            self._thread = threading.Thread(target=self._sample, daemon=True)
            self._thread.start()
        if self.device.startswith("cuda"):
            import torch

            torch.cuda.reset_peak_memory_stats(self.device)
        return self

    def __exit__(self, *exc):
        if self._hwm:
            self._max = max(self._base, _status_mb("VmHWM") or self._base)
            self.how = "vmhwm"
        else:
            self._stop.set()
            self._thread.join()
            self._max = max(self._max, self._rss_mb())
            self.how = "sampled"
        self.peak_mb = self._max - self._base
        self.high_water_mb = self._max
        if self.device.startswith("cuda"):
            import torch

            self.gpu_peak_mb = torch.cuda.max_memory_allocated(self.device) / 2**20
        return False
