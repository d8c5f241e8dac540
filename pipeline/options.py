"""Every option of a run (`RunOptions`): how the log is read, each stage's options, which outputs are
written. Light: the command line reads its flags' defaults here when it starts, before any stage is
imported."""

from __future__ import annotations

from dataclasses import dataclass, field

from .io.options import ReadOptions
from .stages.options import BaselineOptions, CompensationOptions, DetectionOptions, LocateOptions


@dataclass(frozen=True)
class RunOptions:
    """Every option of a run: how the log is read, each stage's options, and which outputs are written.

    Attributes:
        read: the joint columns' unit and separate streams (`ReadOptions`).
        compensation: stages, bias, derivative filter, kernel threads (`CompensationOptions`).
        detection: thresholds and noise (`DetectionOptions`).
        locate: contact kind, plateau, uncertainty draws (`LocateOptions`).
        baseline: the sensor's drift, steps and payloads (`BaselineOptions`).
        residual: write ``residual.parquet`` (on a day-long log the largest output by far;
            events.mcap then has no residual channel).
        stage_columns: add each stage's prediction to it (`ftcollide.io.residual.residual_columns`).
        events_mcap: write ``events.mcap`` (the residual, the robot, events and markers for Foxglove).
        events_ros2: also write ``events_ros2/``, the same as ROS 2 messages in a rosbag2 folder (RViz).
        events_ros1: also write ``events.bag``, the same as ROS 1 messages (``rosbag play`` into ROS 1 RViz).
        shared_script: report.html loads plotly.js from this path, relative to the report folder, instead of
            embedding it (1.75 MB): a batch shares one copy beside its fleet report. None: embedded.
    """

    read: ReadOptions = field(default_factory=ReadOptions)
    compensation: CompensationOptions = field(default_factory=CompensationOptions)
    detection: DetectionOptions = field(default_factory=DetectionOptions)
    locate: LocateOptions = field(default_factory=LocateOptions)
    baseline: BaselineOptions = field(default_factory=BaselineOptions)
    residual: bool = True
    stage_columns: bool = False
    events_mcap: bool = True
    events_ros2: bool = False
    events_ros1: bool = False
    shared_script: str | None = None
