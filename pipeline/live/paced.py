"""A recorded log's results live at its own pace (`collide replay --foxglove`): the log's samples go through
the causal engine of a watch as their times come, from the first viewer's arrival, so that the live view
shows a recording as it happened (to a colleague, or to rehearse the view itself). The alarms and ends go
out as a watch's do (``emit``: JSON lines in the command)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from ..options import RunOptions
from ..robot.model import RobotModel
from .engine import LiveEngine
from .replay import ReplayLog
from .view import ViewProcess
from .watch import Outputs, WatchSetup

STEP_S = 0.005  # the samples that are due are pushed this often


class PacedRun(Outputs):
    """One paced run of ``log``: `run` until its end, the duration or `stop`; `finish` then returns the
    engine's events as a watch's.

    Args:
        name: how messages name the log; setup: the duration; view: the live view;
        wait_s: how long `run` waits for the first viewer before it starts anyway (None: it starts at once).
    """

    def __init__(self, model: RobotModel, options: RunOptions, log: ReplayLog, name: str, setup: WatchSetup,
                 emit: Callable[[dict], None] | None = None, say: Callable[[str], None] | None = None,
                 wait_s: float | None = 60.0, worker: bool = True, view: ViewProcess | None = None) -> None:
        super().__init__(model, setup, emit, say, view)
        self.log, self.name, self.wait_s = log, name, wait_s
        self._stop = threading.Event()
        self.engine = LiveEngine(model, options, name, on_alarm=self._on_alarm, worker=worker,
                                 on_samples=self._view_feed())
        self.started = False  # whether a viewer came before the wait ran out

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> None:
        view = self.view
        if view is not None and self.wait_s is not None:
            until = time.monotonic() + self.wait_s
            while view.counts.clients == 0 and time.monotonic() < until and not self._stop.wait(0.02):
                pass
            self.started = view.counts.clients > 0
        log = self.log
        offset = log.t - log.t[0]
        stamps = np.round(log.t * 1e9).astype(np.int64)
        end = log.t.size if self.setup.duration_s is None else int(np.searchsorted(offset, self.setup.duration_s))
        begun, k = time.monotonic(), 0
        while k < end and not self._stop.is_set():
            due = min(int(np.searchsorted(offset, time.monotonic() - begun, side="right")), end)
            if due > k:
                self.counts.samples += due - k
                self.engine.push(log.t[k:due], log.q[:, k:due], log.dq[:, k:due], log.wrench[k:due].T,
                                 stamps[k:due])
                k = due
            for parts in self.engine.poll():
                self._ended(parts)
            self._stop.wait(STEP_S)
        self.counts.records = k

    def finish(self):
        """The run is over: ``(detection, located, timeline)``, the view's last messages sent."""
        try:
            return self._finish_engine()
        finally:
            if self.alarm_sock is not None:
                self.alarm_sock.close()
