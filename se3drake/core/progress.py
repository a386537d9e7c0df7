"""Progress lines for the long phases before a run: building a formation of many
vehicles, tracing and compiling a loop (:class:`PhaseProgress`).

The rule is the run watch's (:class:`se3drake.run.watch.RunWatch`): shown always,
once the phase has lasted :data:`PROGRESS_AFTER_S`, or never; at most every
:data:`PHASE_EVERY_S` seconds.  It lives in ``core`` because the loop builders
(``loops``) and the compiled backend (``run``) both report through it.
"""

from __future__ import annotations

import sys
import time
from typing import Optional

#: a phase (or a run) longer than this (wall clock, s) shows progress.
PROGRESS_AFTER_S = 2.0
#: a long phase other than the integration shows a line at most this often (s).
PHASE_EVERY_S = 2.0


class PhaseProgress:
    """Progress of a long phase before the run (``label: unit k/N what``) on ``stream``.

    Shown like :class:`RunWatch`'s: always (``progress`` True), once the phase has
    lasted :data:`PROGRESS_AFTER_S` (None), or never (False); at most every
    :data:`PHASE_EVERY_S` seconds.  ``step(k)`` is one clock read when nothing is shown.
    """

    def __init__(self, label: str, total: Optional[int] = None, *, unit: str = "",
                 progress: Optional[bool] = None, stream=None):
        self.label, self.total, self.unit, self.progress = label, total, unit, progress
        self.stream = stream
        self.t0 = time.perf_counter()
        self._last: Optional[float] = None

    @property
    def shown(self) -> bool:
        return self._last is not None

    def _due(self, now) -> bool:
        if self.progress is False:
            return False
        if not (self.progress or now - self.t0 > PROGRESS_AFTER_S):
            return False
        return self._last is None or now - self._last >= PHASE_EVERY_S

    def step(self, k: Optional[int] = None, what: str = "", force: bool = False):
        """Item ``k`` (1-based; None: no count) of the phase is being done (``what``:
        which)."""
        now = time.perf_counter()
        if not (self._due(now) or (force and self.shown)):
            return
        self._last = now
        count = ("" if k is None else f"{k}/{self.total}" if self.total is not None
                 else f"{k}")
        text = " ".join(x for x in (self.unit if count else "", count, what) if x)
        line = f"  {self.label}: {text}  (wall {now - self.t0:.1f} s)\n"
        stream = self.stream if self.stream is not None else sys.stderr
        stream.write(line)
        stream.flush()

    def done(self, what: str = "done"):
        """The last line (only when a line was shown)."""
        if self.shown:
            self.step(self.total, what, force=True)
