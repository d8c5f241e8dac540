"""The options of a simulation tool: the excitation trajectory for calibration. Light: the command line
reads its flags' defaults here when it starts."""

from __future__ import annotations

from dataclasses import dataclass

from ..base.errors import check_number


@dataclass(frozen=True)
class ExcitationOptions:
    """An excitation trajectory for `collide calibrate` (`excitation_trajectory`).

    Attributes:
        duration_s: its length (more than 2 s: 1 s at rest, then a fade-in); rate_hz: its samples per second.
        harmonics, base_hz: the Fourier series per joint and its fundamental (Hz).
        amplitude: each joint's swing, as a fraction of its half range (clipped to the limits).
        candidates, seed: random coefficient sets tried (the best conditioned is kept), and their seed.
        max_speed_rad_s: the largest joint speed allowed; a faster trajectory is slowed down.
    """

    duration_s: float = 120.0
    rate_hz: float = 250.0
    harmonics: int = 5
    base_hz: float = 0.1
    amplitude: float = 1.2
    candidates: int = 30
    seed: int = 0
    max_speed_rad_s: float = 1.5

    def __post_init__(self) -> None:
        check_number("excitation.duration_s", self.duration_s, 2.0, above=True,
                     what="s: 1 s at rest and a fade-in come first")
        check_number("excitation.rate_hz", self.rate_hz, 0.0, above=True, what="Hz")
        check_number("excitation.harmonics", self.harmonics, 1, integer=True)
        check_number("excitation.base_hz", self.base_hz, 0.0, above=True, what="Hz")
        check_number("excitation.amplitude", self.amplitude, 0.0, above=True)
        check_number("excitation.candidates", self.candidates, 1, integer=True)
        check_number("excitation.max_speed_rad_s", self.max_speed_rad_s, 0.0, above=True, what="rad/s")
