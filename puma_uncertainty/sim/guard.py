"""The guarded move: a force-threshold stop in the robot's own controller, in simulation time.

When enabled, the first wrench reading whose measured F_z exceeds the threshold trips it;
``guard_delay`` later the queued commands from then on are dropped and ``guard_velocity`` is
commanded (zero: stop; along the approach under ``compliant``: hold the force v / admittance).
The threshold is ``guard_force``, plus, with ``guard_bias_samples`` N > 0, the sensor's bias: the
mean measured F_z of the first N readings after arming (what a wrist sensor is biased with at
rest before a guarded move; they cannot trip it).  The reaction is in simulation time, so it is
the same at any pace and whatever the latency of whoever watches the force.  The guard trips
once; arming it again (``PumaSimulation.reset``, a change of a ``guard_*`` field) starts over.
"""
from __future__ import annotations


class Guard:
    """The guard's state since it was armed: the bias being taken, the trip."""

    def __init__(self) -> None:
        self.arm()

    def arm(self) -> None:
        self.trip: tuple[float, float] | None = None
        """(time [s], F_z [N]) of the reading that tripped it (F_z NaN for a stick), None before"""
        self._bias_sum = 0.0
        self._bias_n = 0
        self._stuck = 0

    def damper(self, stuck: bool, ticks: int) -> bool:
        """One control period's damper state for a stick guard: True when it has stuck for
        ``ticks`` periods in a row (the caller reacts and records :attr:`trip`)."""
        self._stuck = self._stuck + 1 if stuck else 0
        return self._stuck >= ticks

    def bias(self, samples: int) -> float | None:
        """The bias [N] of ``samples`` readings, 0 without bias samples, None while it is taken."""
        return self._bias_sum / samples if self._bias_n >= samples > 0 else (0.0 if samples == 0 else None)

    def threshold(self, samples: int, force: float) -> float | None:
        """The F_z [N] above which a reading trips the guard now (None while the bias is taken)."""
        bias = self.bias(samples)
        return None if bias is None else bias + force

    def reading(self, force_z: float, samples: int, force: float) -> bool:
        """One measured F_z for the armed, untripped guard: into the bias, or tested; True
        when it trips the guard (the caller reacts and records :attr:`trip`)."""
        if self._bias_n < samples:
            self._bias_sum += force_z   # (in reading order: a client's sum gives the same float)
            self._bias_n += 1
            return False
        return force_z > self.threshold(samples, force)
