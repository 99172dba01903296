"""Impact-force model: peak contact force as a function of the impact speed.

A tool of effective mass ``m_eff`` hitting a surface of stiffness ``k`` at speed ``v`` converts
its kinetic energy into spring energy, ``k x^2 / 2 = m_eff v^2 / 2``, so the peak force is
``k x = sqrt(k m_eff) v``: linear in ``v``.  A robot that keeps pushing after the contact adds a
speed-independent part (the force its controller builds up before it reacts, the target force),
and the measurement and the contact's timing relative to the control loop add scatter that grows
with the speed (puma_sim's peaks at one speed vary by a factor of several), hence

    F_peak = gain * v + offset + (noise + noise_slope * v) xi,  xi ~ N(0, 1)   [N], v [m/s] >= 0.

``calibrate(velocities, peak_forces)`` fits it to measured impacts: ordinary least squares of
the peaks on the speeds (the speeds are commanded, hence known exactly) with a constant ``noise``
= the residual std dev (n - 2 dof); ``heteroscedastic=True``: Gaussian maximum likelihood of
gain, offset, noise, noise_slope >= 0 (weighted least squares of the mean alternated with the
likelihood of the scatter), so that the standardized residuals (F - mean) / scatter have an rms
of 1 on the fitted impacts: :func:`scatter_ratio`, which is also the check on held-out speeds
(the former fit of |residual| sqrt(pi / 2) understated the scatter of heavy-tailed peaks by
~1.4).  In this package the peaks come
from ``puma_sim`` (ROS-free :class:`puma_uncertainty.sim.simulation.PumaSimulation`): approach a
surface at a constant commanded speed, stop on contact with the same controller the trials use,
and take the largest measured wrist force along the approach axis within the post-contact window.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, special

__all__ = ["ImpactModel", "calibrate", "scatter_ratio"]


@dataclass(frozen=True)
class ImpactModel:
    """F_peak = gain * v + offset (+ Gaussian scatter of std ``noise + noise_slope * v``) [N].

    ``gain`` [N s/m] > 0 (physically sqrt(k m_eff)), ``offset`` [N], ``noise`` [N] >= 0,
    ``noise_slope`` [N s/m] >= 0; v [m/s] the impact speed.
    """

    gain: float
    offset: float = 0.0
    noise: float = 0.0
    noise_slope: float = 0.0

    def __post_init__(self) -> None:
        for name in ("gain", "offset", "noise", "noise_slope"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"{name}={getattr(self, name)!r}: must be finite")
        if self.gain <= 0.0:
            raise ValueError(f"gain={self.gain!r}: must be > 0")
        if self.noise < 0.0 or self.noise_slope < 0.0:
            raise ValueError(f"noise={self.noise!r}, noise_slope={self.noise_slope!r}: must be >= 0")

    @property
    def noisy(self) -> bool:
        return self.noise > 0.0 or self.noise_slope > 0.0

    def scatter(self, velocity: np.ndarray | float) -> np.ndarray:
        """Std dev [N] of the peak force at impact speed ``velocity``."""
        return self.noise + self.noise_slope * np.abs(np.asarray(velocity, dtype=float))

    def peak_force(self, velocity: np.ndarray | float) -> np.ndarray:
        """Mean peak force [N] at impact speed ``velocity`` [m/s]."""
        return self.gain * np.abs(np.asarray(velocity, dtype=float)) + self.offset

    def safe_velocity(self, f_max: float) -> float:
        """Largest speed whose mean peak force is <= f_max (negative when none is)."""
        return (float(f_max) - self.offset) / self.gain

    def probability_within(self, velocity: np.ndarray | float, f_max: float) -> np.ndarray:
        """P(F_peak <= f_max) at impact speed ``velocity``: Phi((f_max - mean) / noise), a step at 0 noise."""
        speed = np.abs(np.asarray(velocity, dtype=float))
        margin = float(f_max) - (self.gain * speed + self.offset)
        if not self.noisy:
            return (margin >= 0.0).astype(float)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = margin / (self.noise + self.noise_slope * speed)   # no scatter (at rest): +-inf, the step
        nan = np.isnan(z)
        if nan.any():   # 0 / 0 (on the step: within) or a NaN speed (not within)
            z = np.where(nan, np.where(margin >= 0, np.inf, -np.inf), z)
        return special.ndtr(z)

    def velocity_for_probability(self, probability: float, f_max: float) -> float:
        """Speed at which P(F_peak <= f_max) equals ``probability`` (the safe speed at 0 noise)."""
        if not self.noisy:
            return self.safe_velocity(f_max)
        z = float(special.ndtri(probability))
        den = self.gain + z * self.noise_slope
        if den <= 0.0:
            return math.inf
        return (float(f_max) - self.offset - z * self.noise) / den

    def sample(self, velocity: np.ndarray | float, rng: np.random.Generator) -> np.ndarray:
        mean = self.peak_force(velocity)
        return mean + self.scatter(velocity) * rng.standard_normal(np.shape(mean))


def _check_impacts(velocities: np.ndarray, peak_forces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(velocities, dtype=float).ravel()
    f = np.asarray(peak_forces, dtype=float).ravel()
    if v.size != f.size:
        raise ValueError(f"velocities ({v.size}) and peak_forces ({f.size}) differ in length")
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(f))):
        raise ValueError("velocities and peak_forces must be finite")
    return v, f


def scatter_ratio(model: ImpactModel, velocities: np.ndarray, peak_forces: np.ndarray) -> float:
    """rms of (F - mean) / scatter over measured impacts: 1 when the model's scatter is right."""
    v, f = _check_impacts(velocities, peak_forces)
    if v.size == 0 or not model.noisy:
        raise ValueError(f"scatter_ratio needs >= 1 impact and a noisy model, got {v.size} and {model}")
    return float(np.sqrt(np.mean(((f - model.peak_force(v)) / model.scatter(v)) ** 2)))


def calibrate(velocities: np.ndarray, peak_forces: np.ndarray, heteroscedastic: bool = False) -> ImpactModel:
    """Fit of F_peak = gain * v + offset (+ scatter) to measured impacts (module docstring).

    ``velocities`` [m/s] and ``peak_forces`` [N]: equal-length 1-D arrays, >= 3 impacts at >= 2
    distinct speeds (>= 3 distinct speeds > 0 for ``heteroscedastic``).
    """
    v, f = _check_impacts(velocities, peak_forces)
    if v.size < 3 or np.unique(v).size < 2:
        raise ValueError(f"calibration needs >= 3 impacts at >= 2 distinct speeds, got {v.size}")
    design = np.column_stack([np.abs(v), np.ones_like(v)])
    (gain, offset), *_ = np.linalg.lstsq(design, f, rcond=None)
    residual = f - design @ np.array([gain, offset])
    if gain <= 0.0:
        raise ValueError(f"calibration gives a non-positive gain {gain!r}: the peaks do not grow with speed")
    noise = float(np.sqrt(np.sum(residual**2) / (v.size - 2)))
    if not heteroscedastic:
        return ImpactModel(float(gain), float(offset), noise)
    if np.unique(v).size < 3 or np.any(np.abs(v) <= 0.0):
        raise ValueError("a heteroscedastic calibration needs >= 3 distinct speeds, all > 0")
    speed = np.abs(v)
    scale = noise / max(float(np.mean(speed)), 1e-300)
    sd = np.array([0.5 * noise, 0.5 * scale])    # (noise, noise_slope), a start of the right size
    for _ in range(50):
        w = 1.0 / (sd[0] + sd[1] * speed) ** 2
        (gain, offset), *_ = np.linalg.lstsq(design * np.sqrt(w)[:, None], f * np.sqrt(w), rcond=None)
        r2 = (f - design @ np.array([gain, offset])) ** 2

        def nll(x):   # in units of (noise, scale): both O(1)
            s = x[0] * noise + x[1] * scale * speed
            return float(np.sum(np.log(s) + 0.5 * r2 / s**2))

        fit = optimize.minimize(nll, sd / np.array([noise, scale]), method="L-BFGS-B",
                                bounds=[(1e-9, None), (0.0, None)])
        new = fit.x * np.array([noise, scale])
        if np.allclose(new, sd, rtol=1e-9, atol=0.0):
            break
        sd = new
    if gain <= 0.0:
        raise ValueError(f"calibration gives a non-positive gain {gain!r}: the peaks do not grow with speed")
    base = float(sd[0]) if sd[0] > 1e-6 * noise else 0.0
    return ImpactModel(float(gain), float(offset), base, float(sd[1]))
