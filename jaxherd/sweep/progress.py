"""The progress display of a running sweep: episodes done, rate and ETA."""

from __future__ import annotations

import sys
import time


class Progress:
    """Episodes done, rate and ETA on a text stream.

    On a terminal one line redrawn with ``\\r``; otherwise a plain line every
    ``interval`` seconds and at the end.
    """

    def __init__(self, total: int, done: int = 0, stream=None, label: str = "sweep",
                 interval: float = 10.0, clock=time.monotonic):
        self.total, self.done, self.start_done = total, done, done
        self.stream = sys.stderr if stream is None else stream
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.label, self.interval, self.clock = label, interval, clock
        self.t0 = self.last = clock()
        self.width = 0  # longest line drawn: a shorter redraw pads over it
        self.shown = None  # episodes done in the last plain line

    def message(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def skip(self, n: int) -> None:
        """Count ``n`` episodes found already done (a resume), outside the rate."""
        self.done += n
        self.start_done += n

    def update(self, n: int) -> None:
        self.done += n
        now = self.clock()
        if self.tty:
            self.redraw(self.line(now))
        elif now - self.last >= self.interval:
            self.plain(now)

    def close(self) -> None:
        if self.tty:
            self.redraw(self.line(self.clock()))
            self.stream.write("\n")
        elif self.shown != self.done:
            self.plain(self.clock())

    def plain(self, now: float) -> None:
        self.message(self.line(now))
        self.last, self.shown = now, self.done

    def redraw(self, line: str) -> None:
        self.width = max(self.width, len(line))
        self.stream.write("\r" + line.ljust(self.width))
        self.stream.flush()

    def line(self, now: float) -> str:
        """``label [bar] done/total episodes, rate, ETA`` at clock time ``now``."""
        elapsed = now - self.t0
        rate = (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0
        left = self.total - self.done
        eta = duration(left / rate) if rate > 0 else "?"
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * round(30 * frac)
        return (f"{self.label} [{bar:<30}] {self.done}/{self.total} episodes ({100 * frac:.0f}%), "
                f"{rate:.1f} episodes/s, ETA {eta}")


def duration(seconds: float) -> str:
    """A duration as people read it: ``42 s``, ``3 min 05 s``, ``7 h 02 min``, ``3 d 04 h``."""
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    minutes, s = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes} min {s:02d} s"
    hours = minutes // 60
    if hours < 48:
        return f"{hours} h {minutes % 60:02d} min"
    return f"{hours // 24} d {hours % 24:02d} h"
