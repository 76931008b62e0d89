"""A one-line progress bar on stderr for long runs, with the elapsed time and an estimate of the
time left (no dependency)."""
import sys
import time


class Progress:
    """A one-line progress bar on stderr (no dependency)."""

    def __init__(self, total, label, enabled=True, width=30):
        self.total, self.label, self.enabled, self.width = total, label, enabled, width
        self.last = -1
        self.t0 = time.perf_counter()

    def update(self, k, extra=""):
        if not self.enabled:
            return
        pct = int(100 * k / max(self.total, 1))
        tty = sys.stderr.isatty()
        step = 1 if tty else 10                 # a log file gets a line every 10 %
        if (pct // step == self.last // step and self.last >= 0) and k != self.total:
            return
        self.last = pct
        fill = int(self.width * k / max(self.total, 1))
        bar = "#" * fill + "-" * (self.width - fill)
        el = time.perf_counter() - self.t0
        sys.stderr.write(f"{chr(13) if tty else ''}{self.label} [{bar}] {pct:3d}% {el:6.1f} s {extra:<24}"
                         + ("" if tty else "\n"))
        if k == self.total and tty:
            sys.stderr.write("\n")
        sys.stderr.flush()
