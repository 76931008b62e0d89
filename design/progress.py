"""Progress on stderr for long runs, never hundreds of lines: a bar with the elapsed time and an
estimate of the time left (``Progress``, when the total is known), and a status line for stage
messages (``StatusLine``): rewritten in place on a terminal, in a log one line per phase and at most
one every ``INTERVAL`` seconds within a phase. No dependency."""
import re
import sys
import time

INTERVAL = 30.0          # s between two log lines of the same phase (non-terminal stderr)


class StatusLine:
    """Callable taking one progress message (the stages' ``progress`` argument)."""

    def __init__(self, stream=None, interval=INTERVAL):
        self.stream = stream or sys.stderr
        self.interval = interval
        self.phase, self.last, self.width, self.pending = None, -float("inf"), 0, None

    def __call__(self, message):
        phase = re.split(r"(?<![\w.])\d", message, maxsplit=1)[0]   # the text before the first number
        now = time.perf_counter()
        if self.stream.isatty():
            self.stream.write("\r" + message.ljust(self.width) if phase == self.phase else
                              ("\n" if self.phase is not None else "") + message)
            self.width = len(message)
        elif phase != self.phase or now - self.last >= self.interval:
            if phase != self.phase and self.pending is not None:   # the last word of the phase before
                self.stream.write(f"  {self.pending}\n")
            self.stream.write(f"  {message}\n")
            self.last, self.pending = now, None
        else:
            self.pending = message
        self.phase = phase
        self.stream.flush()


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
        left = el * (self.total - k) / k if k else float("nan")
        sys.stderr.write(f"{chr(13) if tty else ''}{self.label} [{bar}] {pct:3d}% {el:6.1f} s, "
                         f"~{left:.0f} s left {extra:<24}"
                         + ("" if tty else "\n"))
        if k == self.total and tty:
            sys.stderr.write("\n")
        sys.stderr.flush()
