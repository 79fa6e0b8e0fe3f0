"""Progress of an archive run on stderr: a tqdm bar on a terminal, else a plain line every few seconds."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress", "plural"]


def plural(count: int, noun: str) -> str:
    """``1 clip``, ``2 clips``."""
    return f"{count} {noun}{'' if count == 1 else 's'}"


class Progress:
    """A bar (tqdm) on a terminal, else a plain line every ``interval`` seconds."""

    def __init__(self, total: int, stream=None, interval: float = 10.0, tty: bool | None = None):
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream or sys.stderr
        self.interval = interval
        self.t0 = self.last = time.monotonic()
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.bar = None
        if (isatty() if tty is None else tty) and total:
            try:
                from tqdm import tqdm  # optional: plain lines without it
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(total=total, unit="clip", file=self.stream, dynamic_ncols=True,
                                smoothing=0.1, desc="archive")

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += bool(failed)
        if self.bar is not None:
            self.bar.set_postfix_str(f"{self.failed} failed", refresh=False)
            self.bar.update(1)
            return
        now = time.monotonic()
        if now - self.last >= self.interval or self.done == self.total:
            self.last = now
            print(self.line(), file=self.stream, flush=True)

    def line(self) -> str:
        elapsed = max(time.monotonic() - self.t0, 1e-9)
        rate = self.done / elapsed
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        return (f"archive: {self.done}/{plural(self.total, 'clip')}, {self.failed} failed, "
                f"{rate:.2f} clips/s, ETA {_duration(eta)}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _duration(seconds: float) -> str:
    if seconds == float("inf"):
        return "?"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else (f"{m}m{s:02d}s" if m else f"{s}s")
