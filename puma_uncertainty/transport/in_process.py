"""The :class:`~puma_uncertainty.protocols.simulator.Simulator` in this process: puma_sim without ROS.

:class:`InProcessSim` holds a ``PumaSimulation`` built from puma_sim's parameters (its defaults,
overridden by ``parameters``) and drives it with the node's own stepping
(:class:`~puma_uncertainty.transport.stepping.SimStepper`): commands, parameter changes and resets
take effect as the node applies them, and the streams are the readings the node would publish,
stamped as ROS stamps carry them.  A protocol, a seed and a world draw give the same outcome here
as through puma_sim.  Cheap to make (one pybullet DIRECT world, no threads) and seedable per trial
(:meth:`reset` with a seed, e.g. :func:`~puma_uncertainty.protocols.simulator.trial_seed` of a
campaign seed and a trial index).
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from puma_uncertainty.protocols.simulator import STREAMS, Sample, SimStatus, stamp_seconds
from puma_uncertainty.sim.config import sim_config_from
from puma_uncertainty.sim.parameters import AT_RESET, SIM_FIELDS, parameter_table, resolve_robot
from puma_uncertainty.sim.simulation import PumaSimulation
from puma_uncertainty.transport.stepping import SimStepper, Tick

__all__ = ["InProcessSim"]

RATES = ("publish_rate", "joint_state_rate", "clock_rate")


class InProcessSim:
    """puma_sim in process (module docstring): ``parameters`` override puma_sim's defaults (its
    ``robot`` parameters choose the arm); ``streams``: which of
    :data:`~puma_uncertainty.protocols.simulator.STREAMS` to keep."""

    def __init__(self, parameters: Mapping[str, Any] | None = None, streams: Sequence[str] = STREAMS) -> None:
        unknown = [s for s in streams if s not in STREAMS]
        if unknown:
            raise ValueError(f"streams: unknown {unknown!r}; expected some of {STREAMS!r}")
        parameters = dict(parameters or {})
        self.spec = resolve_robot(parameters)
        rows = parameter_table(self.spec)
        self.values = {row.name: row.default for row in rows}
        names = set(self.values)
        self._rows = {row.name: row for row in rows}
        self._check(parameters, names)
        self.values.update(parameters)
        self._config_from = lambda values: sim_config_from(values, self.spec)
        sim = PumaSimulation(self._config_from(self.values))
        self.stepper = SimStepper(sim, self._config_from, set(SIM_FIELDS) - set(AT_RESET),
                                  tuple(float(self.values[n]) for n in RATES))
        self.paused = bool(self.values["start_paused"])
        self._samples: dict[str, list[Sample]] = {s: [] for s in streams}
        self._emit(self.stepper.now())

    @property
    def sim(self) -> PumaSimulation:
        return self.stepper.sim

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> InProcessSim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check(self, values: Mapping[str, Any], names: set[str]) -> None:
        for name, value in values.items():
            if name not in names:
                raise ValueError(f"unknown puma_sim parameter {name!r}")
            reason = self._rows[name].validate(value)
            if reason is not None:
                raise ValueError(f"{name}={value!r}: {reason}")

    def _emit(self, tick: Tick) -> None:
        stamp = stamp_seconds(tick.time)
        if tick.clock and "clock" in self._samples:
            self._samples["clock"][:] = [Sample(stamp, ())]
        if not tick.pub:
            return
        m, truth = tick.measured, tick.truth
        for stream, values in (("wrist_wrench", m[5]), ("tool_pose", tuple(m[3]) + tuple(m[4])),
                               ("ground_truth/tool_pose", tuple(truth[3]) + tuple(truth[4]))):
            if stream in self._samples:
                self._samples[stream].append(Sample(stamp, tuple(values)))   # floats already

    def _tick(self) -> None:
        if self.paused:
            raise RuntimeError("the simulation is paused: nothing more comes")
        self._emit(self.stepper.advance())

    # ---------------------------------------------------------------- the Simulator interface
    def reset(self, seed: int | None = None) -> float:
        self.set_paused(True)
        if seed is not None:
            self.set_parameters({"seed": int(seed)})
        ok, text = self.stepper.reset(self.values)
        if not ok:
            raise RuntimeError(f"puma_sim reset failed: {text}")
        for samples in self._samples.values():
            samples.clear()
        return self.stepper.reset_time

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        """As the node: each value checked against its row, the whole set against the others."""
        self._check(values, set(self.values))
        read_only = [n for n in values if self._rows[n].read_only and values[n] != self.values[n]]
        if read_only:
            raise ValueError(f"read-only puma_sim parameters {read_only!r}")
        candidate = {**self.values, **values}
        self._config_from(candidate)   # ValueError when inconsistent, as the node's cross check
        self.values = candidate
        for name, value in values.items():
            if name in RATES:
                self.stepper.set_rates(*(float(self.values[n]) for n in RATES))
            else:
                self.stepper.configure(name, value)

    def get_parameters(self, names: Sequence[str]) -> dict[str, Any]:
        return {n: self.values[n] for n in names}

    def set_paused(self, paused: bool) -> SimStatus:
        self.paused = bool(paused)
        self.stepper.requests += 1
        return self.status()

    def status(self) -> SimStatus:
        return self.stepper.status(self.paused)

    def send_twist(self, linear: Sequence[float], stamp: float, angular: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self.stepper.command_twist(tuple(float(x) for x in linear), tuple(float(x) for x in angular),
                                   stamp_seconds(max(float(stamp), 0.0)))

    def send_joint_move(self, joint_names: Sequence[str], points: Sequence[tuple[Sequence[float], float]],
                        stamp: float) -> None:
        self.stepper.command_trajectory(list(joint_names), [list(map(float, q)) for q, _ in points],
                                        [stamp_seconds(float(t)) for _, t in points],
                                        stamp_seconds(max(float(stamp), 0.0)))

    def deliver(self, count: int) -> None:
        """Commands are queued as they are sent: only checks that ``count`` are."""
        if self.sim.pending_commands < count:
            raise RuntimeError(f"{self.sim.pending_commands} commands queued, expected {count}")

    def samples(self, stream: str) -> Iterator[Sample]:
        seen = 0
        while True:
            samples = self._samples[stream]
            while seen >= len(samples):
                self._tick()
            yield samples[seen]
            seen += 1

    def latest(self, stream: str) -> Sample:
        while not self._samples[stream]:
            self._tick()
        return self._samples[stream][-1]

    def collected(self, stream: str) -> list[Sample]:
        return list(self._samples[stream])

    def advance_to(self, t: float) -> None:
        while self.sim.time < t:
            self._tick()
