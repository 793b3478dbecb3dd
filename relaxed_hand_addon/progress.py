"""Progress on the command line: a live bar with an ETA on a terminal, plain lines elsewhere.

On a terminal the bar is redrawn in place (at most ten times a second) and erased when the work
ends, so what stays on screen are the result lines.  Into a pipe or a file (CI logs, a farm's
task log) nothing is redrawn: a plain line every ``PLAIN_EVERY_S`` seconds of a long task keeps
the log alive, and the result lines are the same as on a terminal.  No Blender here.
"""

import sys
import time

PLAIN_EVERY_S = 10.0
REDRAW_S = 0.1
WIDTH = 24


def format_seconds(seconds):
    """``42 s``, ``3:05`` or ``1:02:03``."""
    seconds = max(0, int(round(seconds)))
    if seconds < 60:
        return f"{seconds} s"
    m, s = divmod(seconds, 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def eta_text(fraction, elapsed):
    """``ETA 12 s`` from the fraction done so far ("ETA ..." until there is something to go by)."""
    if fraction <= 0.02 or elapsed <= 0.5:
        return "ETA ..."
    return f"ETA {format_seconds(elapsed * (1 - fraction) / fraction)}"


def bar_text(label, fraction, elapsed, detail=""):
    """One bar line: ``label [#####.....]  42%  ETA 12 s  detail``."""
    fraction = min(1.0, max(0.0, fraction))
    filled = int(round(WIDTH * fraction))
    return (f"{label} [{'#' * filled}{'.' * (WIDTH - filled)}] {100 * fraction:3.0f}%  {eta_text(fraction, elapsed)}"
            + (f"  {detail}" if detail else ""))


def plain_text(label, fraction, elapsed, detail=""):
    """The same as one log line: ``label: 42%, ETA 12 s, detail``."""
    return f"{label}: {100 * fraction:.0f}%, {eta_text(fraction, elapsed)}" + (f", {detail}" if detail else "")


class Progress:
    """``update(fraction, detail)`` as work goes; ``line(text)`` prints a result line (above the
    bar on a terminal); ``close()`` erases the bar.  Usable as a context manager."""

    def __init__(self, label, stream=None, interactive=None, clock=time.monotonic):
        self.label = label
        self.stream = stream if stream is not None else sys.stdout
        self.interactive = self.stream.isatty() if interactive is None else interactive
        self._clock = clock
        self._start = clock()
        self._last_draw = -1e9
        self._last_plain = self._start
        self._shown = ""
        self.fraction = 0.0
        self.detail = ""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def elapsed(self):
        return self._clock() - self._start

    def update(self, fraction, detail=None):
        self.fraction = min(1.0, max(self.fraction, float(fraction)))
        if detail is not None:
            self.detail = detail
        now = self._clock()
        if self.interactive:
            if now - self._last_draw >= REDRAW_S:
                self._draw(now)
        elif now - self._last_plain >= PLAIN_EVERY_S and self.fraction < 1.0:
            self._last_plain = now
            self.stream.write(plain_text(self.label, self.fraction, now - self._start, self.detail) + "\n")
            self.stream.flush()

    def _draw(self, now):
        self._last_draw = now
        text = bar_text(self.label, self.fraction, now - self._start, self.detail)
        self.stream.write("\r" + text.ljust(len(self._shown)))
        self.stream.flush()
        self._shown = text

    def _erase(self):
        if self._shown:
            self.stream.write("\r" + " " * len(self._shown) + "\r")
            self._shown = ""

    def line(self, text):
        """A lasting line (a shot done, a hand built)."""
        if self.interactive:
            self._erase()
        self.stream.write(text + "\n")
        if self.interactive:
            self._draw(self._clock())
        self.stream.flush()

    def close(self):
        if self.interactive:
            self._erase()
            self.stream.flush()
