"""A small progress line for long runs, on standard error.

Standard library only. The line shows the simulated time, the percentage of
substeps done, the substep rate and the estimated time left, and is rewritten at
most about four times a second on a terminal (in place, with ``\\r``) and every
few seconds when standard error is a file or a pipe (one line each, so that logs
stay readable). A disabled reporter writes nothing.

The rate and the time left are measured from the first report on: the work before
it (building the problem, compiling the kernels on the first substep) says nothing
about the pace of the run. The last line says why the run ended (``close(reason)``).

Examples
--------
>>> import io
>>> ticks = iter([0.0, 1.0, 2.0, 3.0])
>>> out = io.StringIO()
>>> bar = Progress(100, label="demo", dt=1e-8, stream=out, interval=0.0, clock=lambda: next(ticks))
>>> bar.update(10)                   # after the first substeps (and the compile): no pace yet
>>> bar.update(50)
>>> bar.close("end time reached")
>>> print(out.getvalue().strip())
demo: t = 1e-07 s  10.0%
demo: t = 5e-07 s  50.0%  40 substeps/s  ETA 0:00:01
demo: t = 5e-07 s  50.0%  20 substeps/s  ETA 0:00:02  | end time reached
"""

from __future__ import annotations

import math
import sys
import time as wallclock

from icrit.errors import InputError

#: Least time between two progress lines on a terminal, in s (about four a second).
TTY_INTERVAL = 0.25
#: Least time between two progress lines when standard error is not a terminal, in s.
LOG_INTERVAL = 10.0


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(max(seconds, 0.0)))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}"


class Progress:
    """Progress of a run of ``total`` substeps.

    Parameters
    ----------
    total : int
        Number of substeps the run is expected to take (0: unknown; no percentage or ETA).
    enabled : bool
        ``False``: write nothing at all.
    label : str
        Shown at the start of the line (e.g. the case name).
    dt : float, optional
        Substep in s, to show the simulated time when :meth:`update` is not given it.
    stream : file-like, optional
        Where to write (default: ``sys.stderr`` at the time of writing).
    interval : float, optional
        Least wall time between two lines in s (default :data:`TTY_INTERVAL` on a terminal,
        :data:`LOG_INTERVAL` otherwise).
    clock : callable
        Monotonic wall clock in s.
    """

    def __init__(self, total: int, enabled: bool = True, label: str = "", *, dt: float | None = None,
                 stream=None, interval: float | None = None, clock=wallclock.monotonic):
        if not (isinstance(total, int) and total >= 0):
            raise InputError("progress.total", total, "a number of substeps >= 0")
        if interval is not None and not interval >= 0:
            raise InputError("progress.interval", interval, "a time >= 0 s")
        self.total = total
        self.enabled = bool(enabled)
        self.label = str(label)
        self.dt = dt
        self._stream = stream
        self._interval = interval
        self._clock = clock
        self._start = clock() if self.enabled else 0.0
        self._last_write = -math.inf
        self._done = 0
        self._first: tuple[float, int] | None = None      # (wall time, substeps) of the first report
        self._time: float | None = None
        self._width = 0          # length of the last line written in place
        self._wrote = False
        self._closed = False

    # ------------------------------------------------------------------ output
    @property
    def stream(self):
        return self._stream if self._stream is not None else sys.stderr

    def _is_tty(self) -> bool:
        try:
            return bool(self.stream.isatty())
        except (AttributeError, ValueError, OSError):
            return False

    def line(self, now: float | None = None) -> str:
        """The progress line for the current state (without line ending)."""
        now = self._clock() if now is None else now
        parts = []
        sim_time = self._time if self._time is not None else (self._done * self.dt if self.dt else None)
        if sim_time is not None:
            parts.append(f"t = {sim_time:.4g} s")
        if self.total:
            parts.append(f"{100.0 * min(self._done, self.total) / self.total:.1f}%")
        else:
            parts.append(f"{self._done} substeps")
        rate = math.nan
        if self._first is not None and self._done > self._first[1] and now > self._first[0]:
            rate = (self._done - self._first[1]) / (now - self._first[0])
        if math.isfinite(rate):
            parts.append(f"{rate:.3g} substeps/s")
            if self.total:
                parts.append(f"ETA {_duration((self.total - min(self._done, self.total)) / rate)}")
        prefix = f"{self.label}: " if self.label else ""
        return prefix + "  ".join(parts)

    def _write(self, now: float, final: bool = False, reason: str = "") -> None:
        text = self.line(now) + (f"  | {reason}" if reason else "")
        try:
            if self._is_tty():
                # Rewrite in place; pad to wipe the rest of a longer previous line.
                self.stream.write("\r" + text.ljust(self._width) + ("\n" if final else ""))
                self._width = len(text)
            else:
                self.stream.write(text + "\n")
            self.stream.flush()
        except (OSError, ValueError):
            # A closed or broken stream must never stop a run: go quiet instead.
            self.enabled = False
            return
        self._wrote = True
        self._last_write = now

    # ------------------------------------------------------------------ API
    def update(self, done: int, time: float | None = None) -> None:
        """Report that ``done`` substeps are done so far (a count, not an increment).

        Parameters
        ----------
        done : int
            Substeps done since the start.
        time : float, optional
            Simulated time reached, in s (default: ``done * dt`` when ``dt`` was given).
        """
        if not self.enabled or self._closed:
            return
        self._done = int(done)
        if time is not None:
            self._time = float(time)
        now = self._clock()
        if self._first is None:
            self._first = (now, self._done)
        interval = self._interval if self._interval is not None else (
            TTY_INTERVAL if self._is_tty() else LOG_INTERVAL)
        if now - self._last_write >= interval:
            self._write(now)

    def close(self, reason: str = "") -> None:
        """Write the final line (if anything was reported) with ``reason``, why the run ended, and
        end it. Closing twice does nothing."""
        if self._closed:
            return
        self._closed = True
        if self.enabled and (self._wrote or self._done):
            self._write(self._clock(), final=True, reason=reason)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
