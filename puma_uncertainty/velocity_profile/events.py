"""The binary events of the velocity-profile task, as probabilities of a given profile to 1e-6.

Events (the paper's "Planning of a velocity profile under uncertainty"):

* ``C0``: the plan starts in contact, the surface drawn behind the start (``s_c <= 0``): no
  approach, no impact of the plan; it is neither a success nor an impact (reported apart);
* ``IM``: an impact occurs, i.e. the contact length ``s_c`` lies in ``(0, L]``, ``L`` the end of
  the planned path;
* ``TT``: the obstacle is reached by the approach within ``tau_max``: ``0 < s_c <= s_tau``, the
  commanded length reached at ``tau_max``;
* ``F``: the peak impact force is <= ``f_max`` (certain when there is no impact);
* ``S = TT and F``.

TT and F are *not* independent (both depend on where contact happens), so Psi{S} is computed
directly as the integral over the contact-length density,

    Psi{S} = integral_0^{s_tau} p(s) P(F_peak(v(s)) <= f_max) ds,

where ``v(s)`` is the profile's speed at ``s`` and the last factor ``G`` the impact model's (an
indicator when the model has no noise).  Per grid cell the speed is monotone (constant
acceleration), so with a noise-free model the set where ``v <= v_safe`` is an interval found in
closed form and its probability a difference of normal cdfs.  With a noisy model ``G`` is
monotone inside a cell too: a cell (or part) whose ``G`` varies by less than ``2 TOLERANCE``
between its ends takes the mean of the ends (error <= TOLERANCE times its mass, by
monotonicity); the others are integrated in probability space (nodes at quantiles of the contact
law) by adaptive bisection with 5-point Gauss-Legendre rules, until the two-halves estimate
differs from the whole by at most TOLERANCE times the part's mass.  The masses sum to <= 1, so
the total error is <= TOLERANCE = 1e-7 (the bisection's estimate; tests check 1e-6 against an
independent reference).

Also returned, as in the paper: Psi{IM}, Psi{F|IM}, Psi{F} = 1 - Psi{IM}(1 - Psi{F|IM}), and
Psi{TT} Psi{F}, the (wrong) product under independence, for comparison; and Psi{C0}.

Everything is vectorised over a batch of profiles: ``velocity`` of shape (..., N + 1).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from .impact import ImpactModel
from .model import ContactDistribution, cell_times

__all__ = ["TOLERANCE", "EventProbabilities", "cell_integral", "cell_success", "event_probabilities", "success_cells",
           "success_probability"]

TOLERANCE = 1e-7
# 5-point Gauss-Legendre nodes and weights on [0, 1].
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
_MAX_BISECTIONS = 40


@dataclass(frozen=True)
class EventProbabilities:
    """Psi of the events for one profile (floats) or a batch (arrays of the batch shape)."""

    success: np.ndarray | float      # Psi{S} = Psi{TT and F}
    in_time: np.ndarray | float      # Psi{TT}
    impact: np.ndarray | float       # Psi{IM}
    force_given_impact: np.ndarray | float  # Psi{F | IM}
    force: np.ndarray | float        # Psi{F} = 1 - Psi{IM} (1 - Psi{F|IM})
    independent: np.ndarray | float  # Psi{TT} Psi{F}
    position_at_tau: np.ndarray | float  # s_tau [m]
    start_in_contact: np.ndarray | float  # Psi{C0} = P(s_c <= 0)


def _time_fraction(v: np.ndarray, t: np.ndarray, h: float, tau: float) -> np.ndarray:
    """Fraction u in [0, 1] of each cell covered by time tau_max (constant acceleration)."""
    t0, t1 = t[..., :-1], t[..., 1:]
    v0 = v[..., :-1]
    acc = (v[..., 1:] ** 2 - v0**2) / (2.0 * h)
    with np.errstate(invalid="ignore"):
        delta = np.clip(tau - t0, 0.0, None)
        x = v0 * delta + 0.5 * acc * delta * delta
        u = np.clip(np.nan_to_num(x / h, nan=0.0), 0.0, 1.0)
    u = np.where(t1 <= tau, 1.0, u)
    return np.where(t0 >= tau, 0.0, u)


def _force_interval(v: np.ndarray, v_safe: float) -> tuple[np.ndarray, np.ndarray]:
    """Sub-interval [lo, hi] of each cell where v(u) <= v_safe (v^2 linear in u)."""
    a = v[..., :-1] ** 2
    b = v[..., 1:] ** 2 - a
    if v_safe < 0.0:
        zeros = np.zeros_like(a)
        return zeros, zeros
    # A relative 1e-12 of slack: a point-mass contact exactly at the node where the profile
    # reaches the safe speed counts as safe (closed interval, not lost to rounding).
    c = v_safe**2 * (1.0 + 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.where(b != 0.0, (c - a) / np.where(b != 0.0, b, 1.0), 0.0)
    lo = np.where(b < 0.0, cross, np.where((b == 0.0) & (a > c), 1.0, 0.0))
    hi = np.where(b > 0.0, cross, np.where((b == 0.0) & (a > c), 0.0, 1.0))
    return np.clip(lo, 0.0, 1.0), np.clip(hi, 0.0, 1.0)


def _quantile_rule(contact: ContactDistribution, upper: np.ndarray, pa: np.ndarray, pb: np.ndarray,
                   x: np.ndarray) -> np.ndarray:
    """Contact lengths at the fractions ``x`` of the probability interval [pa, pb] (cdf values,
    or sf values where ``upper``: accurate in both tails)."""
    p = pa[..., None] + (pb - pa)[..., None] * x
    if contact.degenerate:
        return np.full(p.shape, contact.mean)
    z = special.ndtri(np.clip(p, 1e-300, 1.0))
    return contact.mean + contact.std * np.where(upper[..., None], -z, z)


def cell_integral(v0: np.ndarray, v1: np.ndarray, s0: np.ndarray, h: float, a: np.ndarray, b: np.ndarray,
                  contact: ContactDistribution, impact: ImpactModel, f_max: float) -> np.ndarray:
    """Integral over [a, b] (inside the cell [s0, s0 + h] whose speed runs from v0 to v1, v^2
    linear) of p(s) P(F <= f_max | v(s)) ds, to TOLERANCE times its mass (module docstring).
    All arrays of one shape; ``impact`` noisy."""
    mass = contact.mass(a, b)

    def g(s, lo_s, hi_s, c0, c1, base):
        u = (np.clip(s, lo_s, hi_s) - base) / h
        return impact.probability_within(np.sqrt(np.maximum(c0**2 + (c1**2 - c0**2) * u, 0.0)), f_max)

    ends = g(np.stack([a, b], axis=-1), a[..., None], b[..., None], v0[..., None], v1[..., None], s0[..., None])
    out = mass * ends.mean(axis=-1)
    todo = np.flatnonzero((np.abs(ends[..., 1] - ends[..., 0]) > 2.0 * TOLERANCE).ravel() & (mass.ravel() > 0))
    if todo.size == 0:
        return out
    flat = out.reshape(-1)
    cols = [x.reshape(-1)[todo] for x in np.broadcast_arrays(v0, v1, s0, a, b)]
    idx = todo
    c0, c1, base, lo_s, hi_s = cols
    upper = lo_s >= contact.mean
    pa = np.where(upper, contact.sf(lo_s), contact.cdf(lo_s))
    pb = np.where(upper, contact.sf(hi_s), contact.cdf(hi_s))
    args = (lo_s, hi_s, c0, c1, base)

    def rule(qa, qb, sel):
        s = _quantile_rule(contact, upper[sel], qa, qb, _GL_X)
        val = g(s, *(x[sel, None] for x in args)) @ _GL_W
        return np.abs(qb - qa) * val

    sel = np.arange(idx.size)
    whole = rule(pa, pb, sel)
    flat[idx] = 0.0
    for _ in range(_MAX_BISECTIONS):
        mid = 0.5 * (pa + pb)
        left, right = rule(pa, mid, sel), rule(mid, pb, sel)
        halves = left + right
        done = np.abs(halves - whole) <= TOLERANCE * np.abs(pb - pa)
        np.add.at(flat, idx[sel[done]], halves[done])
        keep = ~done
        if not keep.any():
            return out
        sel = np.concatenate([sel[keep], sel[keep]])
        pa, pb = np.concatenate([pa[keep], mid[keep]]), np.concatenate([mid[keep], pb[keep]])
        whole = np.concatenate([left[keep], right[keep]])
    np.add.at(flat, idx[sel], whole)   # not reached for the monotone, bounded integrands here
    return out


def _integral(v: np.ndarray, h: float, lo: np.ndarray, hi: np.ndarray, contact: ContactDistribution,
              impact: ImpactModel, f_max: float) -> np.ndarray:
    """Each cell's integral over [s_i + lo h, s_i + hi h] of p(s) P(F <= f_max | v(s)) ds.

    Whole cells whose P(F <= f_max) is constant (noise-free: the indicator; noisy: within
    2 TOLERANCE between the ends) take the cell's mass times it, computed once for all
    profiles; only the others (the tau_max cell, the cells crossing the safe speed) are
    integrated one by one (:func:`_part`)."""
    s0 = h * np.arange(v.shape[-1] - 1)
    mass = contact.mass(s0, s0 + h)
    whole = (lo <= 0.0) & (hi >= 1.0)
    if impact.noisy:
        g = impact.probability_within(v, f_max)
        g0, g1 = g[..., :-1], g[..., 1:]
        easy = whole & (np.abs(g1 - g0) <= 2.0 * TOLERANCE)
        out = np.where(easy, mass * 0.5 * (g0 + g1), 0.0)
    else:
        easy = whole
        out = np.where(easy, mass, 0.0)
    rest = ~easy & (hi > lo)
    if rest.any():
        v0, v1 = v[..., :-1][rest], v[..., 1:][rest]
        out[rest] = _part(v0, v1, np.broadcast_to(s0, lo.shape)[rest], h, lo[rest], hi[rest], contact, impact, f_max)
    return out


def _part(v0: np.ndarray, v1: np.ndarray, s0: np.ndarray, h: float, lo: np.ndarray, hi: np.ndarray,
          contact: ContactDistribution, impact: ImpactModel, f_max: float) -> np.ndarray:
    a = s0 + lo * h
    b = s0 + np.maximum(hi, lo) * h
    if not impact.noisy:
        # The force interval already holds the indicator.
        return contact.mass(a, b)
    return cell_integral(v0, v1, s0, h, a, b, contact, impact, f_max)


def cell_success(v0: np.ndarray, v1: np.ndarray, s0: np.ndarray, h: float, contact: ContactDistribution,
                 impact: ImpactModel, f_max: float) -> np.ndarray:
    """The share of Psi{S} without the time limit of cells [s0, s0 + h] run from speed v0 to v1
    (arrays of one shape): the probability that contact happens there with force <= f_max."""
    v0, v1, s0 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (v0, v1, s0)))
    if impact.noisy:
        lo, hi = np.zeros(v0.shape), np.ones(v0.shape)
    else:
        lo, hi = _force_interval(np.stack([v0, v1], axis=-1), impact.safe_velocity(f_max))
        lo, hi = lo[..., 0], hi[..., 0]
    return _part(v0, v1, s0, h, lo, hi, contact, impact, f_max)


def _check(velocity: np.ndarray, tau_max: float, f_max: float) -> np.ndarray:
    v = np.asarray(velocity, dtype=float)
    if v.shape[-1] < 2:
        raise ValueError(f"velocity needs >= 2 nodes, got shape {v.shape}")
    if not (tau_max > 0.0):
        raise ValueError(f"tau_max={tau_max!r}: must be > 0")
    if not (f_max > 0.0):
        raise ValueError(f"f_max={f_max!r}: must be > 0")
    return v


def _success_parts(v: np.ndarray, h: float, contact: ContactDistribution, impact: ImpactModel, tau_max: float,
                   f_max: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(each cell's share of Psi{S}, the time fraction of each cell, the force interval [lo, hi]
    of each cell): what every Psi here starts from."""
    t = np.concatenate([np.zeros(v.shape[:-1] + (1,)), np.cumsum(cell_times(v, h), axis=-1)], axis=-1)
    u_time = _time_fraction(v, t, h, tau_max)
    if not impact.noisy:
        f_lo, f_hi = _force_interval(v, impact.safe_velocity(f_max))
    else:
        f_lo, f_hi = np.zeros_like(u_time), np.ones_like(u_time)
    cells = _integral(v, h, f_lo, np.minimum(f_hi, u_time), contact, impact, f_max)
    return cells, u_time, f_lo, f_hi


def event_probabilities(velocity: np.ndarray, resolution: float, contact: ContactDistribution,
                        impact: ImpactModel, tau_max: float, f_max: float) -> EventProbabilities:
    """Psi{S}, Psi{TT}, Psi{IM}, Psi{F|IM}, Psi{F}, Psi{C0} of the profile(s) ``velocity`` (module docstring).

    ``velocity`` [m/s]: node speeds (..., N + 1) on the grid s_i = i * resolution [m], starting
    at the tool's start; ``tau_max`` [s] > 0, ``f_max`` [N] > 0.
    """
    v = _check(velocity, tau_max, f_max)
    h = float(resolution)
    cells, u_time, f_lo, f_hi = _success_parts(v, h, contact, impact, tau_max, f_max)
    success = cells.sum(axis=-1)
    f_and_im = _integral(v, h, f_lo, f_hi, contact, impact, f_max).sum(axis=-1)
    length = h * (v.shape[-1] - 1)
    s_tau = h * u_time.sum(axis=-1)
    in_time = contact.mass(0.0, s_tau)
    im = np.broadcast_to(contact.mass(0.0, length), success.shape).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        f_given_im = np.where(im > 0.0, f_and_im / np.where(im > 0.0, im, 1.0), 1.0)
    force = 1.0 - im * (1.0 - f_given_im)
    c0 = np.broadcast_to(contact.cdf(0.0), success.shape).astype(float)
    out = EventProbabilities(success=np.clip(success, 0.0, 1.0), in_time=in_time, impact=im,
                             force_given_impact=np.clip(f_given_im, 0.0, 1.0), force=force,
                             independent=in_time * force, position_at_tau=s_tau, start_in_contact=c0)
    if v.ndim == 1:
        out = EventProbabilities(**{k: float(np.asarray(x)) for k, x in out.__dict__.items()})
    return out


def success_cells(velocity: np.ndarray, resolution: float, contact: ContactDistribution,
                  impact: ImpactModel, tau_max: float, f_max: float) -> np.ndarray:
    """Psi{S} split by where contact happens: each cell's share (..., N); their sum is
    :func:`success_probability` (a start in contact is no share of it)."""
    v = np.asarray(velocity, dtype=float)
    cells, *_ = _success_parts(v, float(resolution), contact, impact, tau_max, f_max)
    return cells


def success_probability(velocity: np.ndarray, resolution: float, contact: ContactDistribution,
                        impact: ImpactModel, tau_max: float, f_max: float) -> np.ndarray | float:
    """Psi{S} of the profile(s) ``velocity``, the same value as ``event_probabilities(...).success``
    for about half the work (the other events are not computed)."""
    v = _check(velocity, tau_max, f_max)
    cells, *_ = _success_parts(v, float(resolution), contact, impact, tau_max, f_max)
    success = np.clip(cells.sum(axis=-1), 0.0, 1.0)
    return float(success) if v.ndim == 1 else success
