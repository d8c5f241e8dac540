"""A watch on a recording as it is written (`collide watch --follow`): the messages of an MCAP file or a
rosbag2 folder that a recorder is still writing (`ftcollide.io.follow.FollowStream`), through the same
causal engine as a watch on the wires, with the same outputs (alarm lines, datagrams, a command, events
and the report at the end).

No sample waits for a later one beyond what the writer holds back: how late an alarm comes is how long
the writer keeps its messages before they reach the file (a chunk's worth; see the stream's docstring),
plus the joints' interpolation (the next few joint messages). The recording is its own record: the watch
writes none, and `collide run` on the finished file computes the same events.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from ..io.follow import FollowStream
from ..options import RunOptions
from ..robot.model import RobotModel
from .engine import LiveEngine
from .view import ViewProcess
from .watch import Outputs, WatchSetup


class FollowWatch(Outputs):
    """One watch of a recording being written: `run` until its data ends, the duration, or `stop`.

    Args:
        path: the MCAP file or rosbag2 folder; setup: where alarms go (its streams are not used) and the
            duration; emit, say, view: as for `ftcollide.live.watch.Watch`; worker: locate on a process of its own.
    """

    def __init__(self, model: RobotModel, options: RunOptions, path: str | Path, setup: WatchSetup,
                 emit: Callable[[dict], None] | None = None, say: Callable[[str], None] | None = None,
                 worker: bool = True, view: ViewProcess | None = None) -> None:
        super().__init__(model, setup, emit, say, view)
        self.path = Path(path)
        self.name = str(self.path)
        self._stop = threading.Event()
        read = options.read
        self.stream = FollowStream(self.path, model, read.joint_topic, read.wrench_topic, stop=self._stop,
                                   say=self.say_text)
        self.engine = LiveEngine(model, options, self.name, on_alarm=self._on_alarm, worker=worker,
                                 on_samples=self._view_feed())

    def recording(self) -> Path:
        return self.path

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> None:
        """Read and compute as the recording grows, until its data ends, the duration or a stop."""
        timer = None
        if self.setup.duration_s is not None:
            timer = threading.Timer(self.setup.duration_s, self._stop.set)
            timer.daemon = True
            timer.start()
        m = self.model
        try:
            for t, q, dq, wrench, t_ns in self.stream:
                if t.size:
                    self.counts.samples += t.size
                    self.engine.push(t, m.expand(q), None if dq is None else m.expand(dq, rates=True), wrench, t_ns)
                for parts in self.engine.poll():
                    self._ended(parts)
        finally:
            if timer is not None:
                timer.cancel()
        self.counts.records = self.stream.messages

    def finish(self):
        """The watch is over: ``(detection, located, timeline)``, as `ftcollide.live.watch.Watch.finish`."""
        try:
            result = self._finish_engine()
            for note in self.stream.notes:
                self.say_text(note)
            return result
        finally:
            self.stream.close()
            if self.alarm_sock is not None:
                self.alarm_sock.close()
