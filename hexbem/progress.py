"""Progress of long work (far-field fits, time integration) for a terminal, a log file, or nobody.

``mode`` is ``"bar"`` (a tqdm bar; for a terminal), ``"lines"`` (plain, complete lines at most every 10 %
of the work or every ``every`` seconds, default ``$HEXBEM_PROGRESS_EVERY`` or 30; for a log file or a batch job, where a bar's carriage returns and
cursor escapes would fill the log) or ``"off"`` (``--quiet``). :func:`choose_mode` picks ``bar`` when
the stream is a terminal and ``lines`` otherwise.

>>> import io
>>> out = io.StringIO()
>>> p = Reporter("run N = 4", total=10.0, unit="t", mode="lines", stream=out, every=0.0)
>>> p.update(5.0, "3 events"); p.update(10.0, "4 events"); p.close()
>>> print(out.getvalue())   # doctest: +ELLIPSIS
run N = 4: t = 5/10 (50 %), 3 events, 0 s elapsed, ~0 s left
run N = 4: t = 10/10 (100 %), 4 events, 0 s elapsed
<BLANKLINE>
"""

from __future__ import annotations

import os
import sys
import time

__all__ = ["Reporter", "choose_mode", "FarFieldProgress", "RunProgress"]

MODES = ("bar", "lines", "off")


def choose_mode(quiet: bool = False, stream=None) -> str:
    """``"off"`` when quiet, else ``"bar"`` on a terminal and ``"lines"`` when ``stream`` (stderr) is not one."""
    if quiet:
        return "off"
    stream = sys.stderr if stream is None else stream
    try:
        return "bar" if stream.isatty() else "lines"
    except (AttributeError, ValueError):   # a closed or fake stream
        return "lines"


def _every() -> float:
    """Seconds between the lines of a log: ``$HEXBEM_PROGRESS_EVERY`` (default 30)."""
    try:
        return max(0.0, float(os.environ.get("HEXBEM_PROGRESS_EVERY", "30")))
    except ValueError:
        return 30.0


class Reporter:
    """One piece of work from 0 to ``total`` (in ``unit``), shown as ``mode`` says."""

    def __init__(self, desc: str, total: float, unit: str, mode: str = "bar", stream=None,
                 every: float | None = None):
        if every is None:
            every = _every()
        if mode not in MODES:
            raise ValueError(f"progress mode {mode!r} is not one of {MODES}")
        self.desc, self.total, self.unit, self.mode, self.every = desc, float(total), unit, mode, every
        self.stream = sys.stderr if stream is None else stream
        self.start = time.monotonic()
        self.n = 0.0
        self._last_time, self._last_tenth = self.start, 0
        self.note = ""
        self._printed = None
        self.bar = None
        if mode == "bar":
            from tqdm import tqdm

            fmt = ("{l_bar}{bar}| " + unit + " = {n:.1f}/{total:g} [{elapsed}<{remaining}{postfix}]"
                   if unit == "t" else None)
            self.bar = tqdm(total=total, unit=unit, desc=desc, file=self.stream, bar_format=fmt, leave=True)

    def update(self, n: float, note: str = "", total: float | None = None):
        """Set the work done to ``n`` (absolute), with an optional ``note`` (e.g. the event count)."""
        if total is not None:
            self.total = float(total)
        self.n = float(n)
        if self.bar is not None:
            self.bar.total = self.total
            self.bar.update(self.n - self.bar.n)
            if note:
                self.bar.set_postfix_str(note, refresh=False)
        elif self.mode == "lines":
            self.note = note
            tenth = int(10 * self.n / self.total) if self.total > 0 else 10
            now = time.monotonic()
            # A line per tenth of the work, but not more often than every ``every``/6 s: a log of a short run
            # gets its closing line only, one of a long run a line every few minutes at most every 10 %.
            if (tenth > self._last_tenth and now - self._last_time >= self.every / 6) or \
                    now - self._last_time >= self.every:
                self._last_tenth, self._last_time = tenth, now
                self._line(note)

    def _line(self, note: str):
        elapsed = time.monotonic() - self.start
        frac = self.n / self.total if self.total > 0 else 1.0
        left = f", ~{elapsed * (1 - frac) / frac:.0f} s left" if 0 < frac < 1 else ""
        self._printed = self.n
        text = (f"{self.desc}: {self.unit} = {self.n:g}/{self.total:g} ({100 * frac:.0f} %)"
                f"{', ' + note if note else ''}, {elapsed:.0f} s elapsed{left}")
        try:
            print(text, file=self.stream, flush=True)
        except (BrokenPipeError, ValueError):   # the log went away; the work goes on
            self.mode = "off"

    def close(self):
        """End the display: close the bar, or write the closing line of a log."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        elif self.mode == "lines":
            if self._printed != self.n:
                self._line(self.note)
            self.mode = "off"


class FarFieldProgress:
    """Progress of a far field's one-off computation: ``(done, total[, unit])`` from :mod:`hexbem.kernel`
    (s-nodes) or :mod:`hexbem.modal` (Lanczos blocks, then eigen-solves); one reporter per unit, in turn."""

    def __init__(self, case, mode: str = "bar"):
        self.modal = case.boundary.kernel == "recursive" and case.boundary.far_field == "half-plane"
        self.desc = f"{'modal fit' if self.modal else 'kernel'} N = {case.lattice.N}"
        self.mode = mode
        self.reporter = None
        self.unit = None

    def __call__(self, done, total, unit=None):
        unit = unit or ("Lanczos block" if self.modal else "s-node")
        if self.reporter is None or self.unit != unit:
            self.close()
            self.reporter = Reporter(self.desc, total, unit, self.mode)
            self.unit = unit
        self.reporter.update(done, total=total)   # refinement adds nodes, growth of a fit adds blocks

    def close(self):
        if self.reporter is not None:
            self.reporter.close()
            self.reporter = None


class RunProgress:
    """Progress of a time integration to ``t_end``: a callable ``(t, n_events)`` for
    :func:`hexbem.solver.integrate`, created on first use so that a refused case shows no empty bar."""

    def __init__(self, name: str, t_end: float, mode: str = "bar"):
        self.name, self.t_end, self.mode = name, float(t_end), mode
        self.reporter = None

    def __call__(self, t, n_events):
        if self.reporter is None:
            self.reporter = Reporter(self.name, self.t_end, "t", self.mode)
        self.reporter.update(t, f"{n_events} events")

    def close(self):
        if self.reporter is not None:
            self.reporter.close()
            self.reporter = None
