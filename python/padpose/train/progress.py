"""A one-line progress bar on stderr (no dependency)."""
from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress bar on stderr (no dependency)."""

    def __init__(self, total: int, label: str = "", stream=None, width: int = 28):
        self.total, self.label, self.width = max(1, total), label, width
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.monotonic()
        self.n = 0
        self._last = 0.0

    def update(self, n: int = 1, info: str = "") -> None:
        self.n += n
        now = time.monotonic()
        if now - self._last < 0.2 and self.n < self.total:
            return
        self._last = now
        frac = min(1.0, self.n / self.total)
        el = now - self.t0
        eta = el / frac - el if frac > 0 else 0
        bar = "#" * int(frac * self.width) + "." * (self.width - int(frac * self.width))
        self.stream.write(f"\r{self.label} [{bar}] {100 * frac:3.0f}% {info} eta {int(eta) // 60}:{int(eta) % 60:02d} ")
        self.stream.flush()

    def close(self) -> None:
        self.stream.write("\n")
        self.stream.flush()
