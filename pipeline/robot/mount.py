"""The sensor mount's dominant mode: what a compliant mount adds to the reading.

A robot on a sensor on a plate, a table or a pedestal does not load the
sensor rigidly: the structure under it has a mode (tens of hertz), and the
sensor reads the wrench through it. With one dominant mode the reading is
the wrench through ``G(s) = ω² / (s² + 2ζωs + ω²)``: unit gain at rest, a
resonant peak at ``f = ω / 2π``. A push or an impact rings it; the ringing
of a contact on a moving link mixes wrenches of poses the link has left, and
bends the contact's line of action (a MuJoCo cell with an 18 Hz mode,
ζ = 0.05: the median position error 2.3 mm, against 0.15 mm without it).

`MountMode` is stated in the model file with the sensor (``[sensor] mode``);
compensation then reads the wrench back through ``1 / G(s)``
(`ftcollide.stages.compensate.pieces`): ``w = r + (2ζ/ω) ṙ + r̈ / ω²``,
the reading's derivatives from a short Savitzky–Golay fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class MountMode:
    """The mount's mode: natural frequency (Hz), damping ratio, and where the values came from."""

    frequency_hz: float
    damping: float
    fitted: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def inverse(self) -> tuple[float, float]:
        """``(2ζ/ω, 1/ω²)``: the weights of ṙ and r̈ in ``1 / G(s)``."""
        w = 2.0 * math.pi * self.frequency_hz
        return 2.0 * self.damping / w, 1.0 / (w * w)

    def as_dict(self) -> dict[str, Any]:
        return {"frequency_hz": float(self.frequency_hz), "damping": float(self.damping),
                **({"fitted": dict(self.fitted)} if self.fitted else {})}
