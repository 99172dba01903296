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
monotonicity); in the others G runs through its transition within the cell: the part where G
lies within TOLERANCE of 0 or 1 (G monotone: an interval at either end, found from the speeds of
those probabilities) takes the mean of its ends too, and the rest, the transition band, is
integrated in probability space (nodes at quantiles of the contact law: a law narrower than the
band is not missed), split into parts of equal probability, one per 1.5 of the force margin's
standard score across it, each by adaptive bisection with 5-point Gauss-Legendre rules until the
two-halves estimate differs from the whole by at most TOLERANCE times the part's mass.  The
masses sum to <= 1, so the total error is <= TOLERANCE = 1e-7 (the bisection's estimate; tests
check 1e-6 against independent references, contact laws narrower than a cell included).  Only
the cells within the window that holds all but TAIL = 1e-12 of the contact law are evaluated;
the others count as 0 (so Psi{S} is low by at most TAIL, never high).

Also returned, as in the paper: Psi{IM}, Psi{F|IM}, Psi{F} = 1 - Psi{IM}(1 - Psi{F|IM}), and
Psi{TT} Psi{F}, the (wrong) product under independence, for comparison; and Psi{C0}.

Everything is vectorised over a batch of profiles: ``velocity`` of shape (..., N + 1).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import special

from .impact import ImpactModel
from .model import ContactDistribution, cell_times

__all__ = ["TAIL", "TOLERANCE", "EventProbabilities", "cell_integral", "cell_success", "event_probabilities", "success_cells",
           "success_probability", "window_bounds", "window_nodes", "window_start", "window_success"]

TOLERANCE = 1e-7
# Contact mass outside the evaluated window of cells (both tails together).
TAIL = 1e-12
_TAIL_Z = -float(special.ndtri(0.5 * TAIL))
# A cell's transition band is split into parts of equal probability, one per Z_PER_PANEL of the
# force margin's standard score across it (at most MAX_PANELS), each then bisected as needed:
# parts narrow enough that almost all pass the first two-halves test (fewer vectorised rounds).
Z_PER_PANEL = 1.5
MAX_PANELS = 16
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
    before = t0 < tau
    u = (before & (t1 <= tau)).astype(float)
    part = before & (t1 > tau)     # the cell tau_max falls into: at most one per profile
    if part.any():
        v0, v1, delta = v[..., :-1][part], v[..., 1:][part], tau - t0[part]
        acc = (v1**2 - v0**2) / (2.0 * h)
        with np.errstate(invalid="ignore"):
            x = (v0 * delta + 0.5 * acc * delta * delta) / h
        u[part] = np.minimum(np.maximum(np.where(np.isnan(x), 0.0, x), 0.0), 1.0)
    return u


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
    z = special.ndtri(np.minimum(np.maximum(p, 1e-300), 1.0))
    z *= np.where(upper, -contact.std, contact.std)[..., None]
    z += contact.mean
    return z


@functools.lru_cache(maxsize=64)
def _band_speeds(impact: ImpactModel, f_max: float) -> np.ndarray:
    """The speeds at which P(F <= f_max) is TOLERANCE and 1 - TOLERANCE (0 when below rest)."""
    return np.maximum([impact.velocity_for_probability(p, f_max) for p in (TOLERANCE, 1.0 - TOLERANCE)], 0.0)


def _band(impact: ImpactModel, f_max: float, c0: np.ndarray, dc: np.ndarray, base: np.ndarray, h: float,
          lo_s: np.ndarray, hi_s: np.ndarray) -> np.ndarray:
    """[a', b'] (columns) inside the parts [lo_s, hi_s] of cells (v^2 = c0 + dc u over the cell
    [base, base + h], u in [0, 1]) outside of which G is within TOLERANCE of 0 or 1: between the
    speeds of those probabilities (G is monotone in the speed).  Where no speed has them the band
    is not right; the caller checks G at its ends."""
    v2 = _band_speeds(impact, f_max) ** 2
    lo_s, hi_s = lo_s[:, None], hi_s[:, None]
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        s = base[:, None] + h * ((v2 - c0[:, None]) / dc[:, None])
    s = np.where(dc[:, None] != 0.0, s, np.concatenate([lo_s, hi_s], axis=1))   # constant speed: no band
    s.sort(axis=1)
    return np.minimum(np.maximum(s, lo_s), hi_s)


# The 5-point rule on [0, 1] and on its two halves, as fractions of an interval and weights.
_RULES_X = np.concatenate([_GL_X, 0.5 * _GL_X, 0.5 + 0.5 * _GL_X])
_RULES_W = np.zeros((15, 3))
_RULES_W[:5, 0], _RULES_W[5:10, 1], _RULES_W[10:, 2] = _GL_W, 0.5 * _GL_W, 0.5 * _GL_W


def cell_integral(v0: np.ndarray, v1: np.ndarray, s0: np.ndarray, h: float, a: np.ndarray, b: np.ndarray,
                  contact: ContactDistribution, impact: ImpactModel, f_max: float) -> np.ndarray:
    """Integral over [a, b] (inside the cell [s0, s0 + h] whose speed runs from v0 to v1, v^2
    linear) of p(s) P(F <= f_max | v(s)) ds, to TOLERANCE times its mass (module docstring).
    Arrays of one shape; ``impact`` noisy."""
    shape = np.shape(a)
    v0, v1, s0, a, b = (np.ravel(x) for x in (v0, v1, s0, a, b))
    c0 = v0**2
    dc = v1**2 - c0
    # v^2 = c0 + dc (s - s0) / h = start + slope s in the cell
    start, slope = c0 - dc * (s0 / h), dc / h

    def g(s, cells):
        """G at lengths s (cells, k) in the parts of ``cells`` (a node may leave its part by rounding)."""
        v2 = slope[cells, None] * s
        v2 += start[cells, None]
        return impact.probability_within(np.sqrt(np.maximum(v2, 0.0, out=v2), out=v2), f_max)

    # Per part: its ends and the transition band's, G and the contact law's cdf and sf there.
    every = np.arange(a.size)
    pts = np.concatenate([a[:, None], _band(impact, f_max, c0, dc, s0, h, a, b), b[:, None]], axis=1)
    gp, cdf, sf = g(pts, every), contact.cdf(pts), contact.sf(pts)

    def mass(i, j):   # P(pts_i < s_c <= pts_j), as ContactDistribution.mass (both tails accurate)
        m = np.where(pts[:, i] >= contact.mean, sf[:, i] - sf[:, j], cdf[:, j] - cdf[:, i])
        return np.minimum(np.maximum(m, 0.0), 1.0)

    total = mass(0, 3)
    out = total * (0.5 * (gp[:, 0] + gp[:, 3]))
    hard = np.flatnonzero((np.abs(gp[:, 3] - gp[:, 0]) > 2.0 * TOLERANCE) & (total > 0))
    if hard.size == 0:
        return out.reshape(shape)
    pts, gp, cdf, sf = pts[hard], gp[hard], cdf[hard], sf[hard]
    # Outside the band G is within TOLERANCE of its value at the part's end: the mean of the
    # ends (checked: where the band's speeds do not apply, the band is the whole part).
    wrong = (np.abs(gp[:, 1] - gp[:, 0]) > 2.0 * TOLERANCE) | (np.abs(gp[:, 3] - gp[:, 2]) > 2.0 * TOLERANCE)
    if wrong.any():
        for x in (pts, gp, cdf, sf):
            x[wrong, 1], x[wrong, 2] = x[wrong, 0], x[wrong, 3]
    out[hard] = mass(0, 1) * (0.5 * (gp[:, 0] + gp[:, 1])) + mass(2, 3) * (0.5 * (gp[:, 2] + gp[:, 3]))
    upper = pts[:, 1] >= contact.mean
    qa, qb = np.where(upper, sf[:, 1], cdf[:, 1]), np.where(upper, sf[:, 2], cdf[:, 2])
    z = special.ndtri(np.minimum(np.maximum(gp[:, 1:3], 1e-300), 1.0))
    panels = np.minimum(np.maximum(np.ceil(np.abs(z[:, 1] - z[:, 0]) / Z_PER_PANEL), 1), MAX_PANELS).astype(int)
    sel = np.repeat(np.arange(hard.size), panels)
    k = np.arange(sel.size) - np.repeat(np.cumsum(panels) - panels, panels)
    n, qa, dq = panels[sel], qa[sel], (qb - qa)[sel]
    pa, pb = qa + dq * (k / n), qa + dq * ((k + 1) / n)
    for _ in range(_MAX_BISECTIONS):
        # The 5-point rule on each [pa, pb] and on its two halves, in one evaluation.
        s = _quantile_rule(contact, upper[sel], pa, pb, _RULES_X)
        whole, left, right = ((g(s, hard[sel]) @ _RULES_W) * np.abs(pb - pa)[:, None]).T
        halves = left + right
        done = np.abs(halves - whole) <= TOLERANCE * np.abs(pb - pa)
        np.add.at(out, hard[sel[done]], halves[done])
        keep = ~done
        if not keep.any():
            return out.reshape(shape)
        mid = 0.5 * (pa + pb)
        sel = np.concatenate([sel[keep], sel[keep]])
        pa, pb = np.concatenate([pa[keep], mid[keep]]), np.concatenate([mid[keep], pb[keep]])
    s = _quantile_rule(contact, upper[sel], pa, pb, _GL_X)
    np.add.at(out, hard[sel], np.abs(pb - pa) * (g(s, hard[sel]) @ _GL_W))   # not reached here (bounded, monotone)
    return out.reshape(shape)


@functools.lru_cache(maxsize=64)
def _window(contact: ContactDistribution, h: float, n: int) -> tuple[int, int, np.ndarray, np.ndarray]:
    """(i0, i1, starts, masses) of the cells [i0, i1) of a path of n cells of length h that hold
    all of the contact law but at most TAIL (a cell more on either side: a point mass on a node).
    The same for every profile of a problem, hence cached (read-only arrays)."""
    half = 0.0 if contact.degenerate else _TAIL_Z * contact.std
    i0 = min(max(math.floor((contact.mean - half) / h) - 1, 0), n)
    i1 = min(max(math.ceil((contact.mean + half) / h) + 1, i0), n)
    s0 = h * np.arange(i0, i1)
    mass = contact.mass(s0, s0 + h)
    s0.flags.writeable = mass.flags.writeable = False
    return i0, i1, s0, mass


def _integral(v: np.ndarray, h: float, lo: np.ndarray, hi: np.ndarray, s0: np.ndarray, mass: np.ndarray,
              contact: ContactDistribution, impact: ImpactModel, f_max: float,
              bounds: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Each cell's integral over [s0 + lo h, s0 + hi h] of p(s) P(F <= f_max | v(s)) ds (cells
    starting at ``s0`` with contact masses ``mass``, node speeds ``v``); ``bounds``: (lower,
    upper) bounds on them instead, the integrated cells by their mass times the smaller and the
    larger P(F <= f_max) at their ends (monotone in a cell).

    Whole cells whose P(F <= f_max) is constant (noise-free: the indicator; noisy: within
    2 TOLERANCE between the ends) take the cell's mass times it, computed once for all
    profiles; only the others (the tau_max cell, the cells crossing the safe speed) are
    integrated one by one (:func:`_part`)."""
    whole = (lo <= 0.0) & (hi >= 1.0)
    if impact.noisy:
        g = impact.probability_within(v, f_max)
        g0, g1 = g[..., :-1], g[..., 1:]
        easy = whole & (np.abs(g1 - g0) <= 2.0 * TOLERANCE)
        out = mass * (0.5 * (g0 + g1))
        out[~easy] = 0.0
    else:
        easy = whole
        out = np.where(easy, mass, 0.0)
    rest = ~easy & (hi > lo)
    if bounds:
        out = (out, out.copy())
    if rest.any():
        args = (v[..., :-1][rest], v[..., 1:][rest], np.broadcast_to(s0, lo.shape)[rest], h, lo[rest], hi[rest],
                contact, impact, f_max)
        if bounds:
            out[0][rest], out[1][rest] = _part_bounds(*args)
        else:
            out[rest] = _part(*args)
    return out


def _part(v0: np.ndarray, v1: np.ndarray, s0: np.ndarray, h: float, lo: np.ndarray, hi: np.ndarray,
          contact: ContactDistribution, impact: ImpactModel, f_max: float) -> np.ndarray:
    a = s0 + lo * h
    b = s0 + np.maximum(hi, lo) * h
    if not impact.noisy:
        # The force interval already holds the indicator.
        return contact.mass(a, b)
    return cell_integral(v0, v1, s0, h, a, b, contact, impact, f_max)


def _part_bounds(v0: np.ndarray, v1: np.ndarray, s0: np.ndarray, h: float, lo: np.ndarray, hi: np.ndarray,
                 contact: ContactDistribution, impact: ImpactModel, f_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on :func:`_part`: the part's mass times the smaller and the larger G at its ends."""
    if not impact.noisy:
        m = _part(v0, v1, s0, h, lo, hi, contact, impact, f_max)
        return m, m
    u = np.stack([lo, np.maximum(hi, lo)])
    g = impact.probability_within(np.sqrt(np.maximum(v0**2 + (v1**2 - v0**2) * u, 0.0)), f_max)
    m = contact.mass(s0 + u[0] * h, s0 + u[1] * h)
    return m * np.min(g, axis=0), m * np.max(g, axis=0)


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


def _check_limits(tau_max: float, f_max: float) -> None:
    if not (tau_max > 0.0):
        raise ValueError(f"tau_max={tau_max!r}: must be > 0")
    if not (f_max > 0.0):
        raise ValueError(f"f_max={f_max!r}: must be > 0")


def _check_profile(velocity: np.ndarray, tau_max: float, f_max: float) -> np.ndarray:
    v = np.asarray(velocity, dtype=float)
    if v.shape[-1] < 2:
        raise ValueError(f"velocity needs >= 2 nodes, got shape {v.shape}")
    _check_limits(tau_max, f_max)
    return v


def window_start(contact: ContactDistribution, resolution: float, steps: int) -> int:
    """The first node of the window (module docstring) on a path of ``steps`` cells."""
    return _window(contact, float(resolution), steps)[0]


def window_nodes(velocity: np.ndarray, resolution: float, contact: ContactDistribution, start: int = 0,
                 time: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(speeds, times): the node speeds and times (..., W + 1) over the cells Psi{S} is evaluated
    on (the window of the module docstring) of profile(s) whose node speeds from node ``start``
    (at most :func:`window_start`) on are ``velocity`` (..., N + 1 - start), reached at ``time``
    [s].  :func:`window_success` takes them: a large batch of profiles can be made (from where
    they differ) and cut down to its windows in parts, then evaluated at once."""
    v = np.asarray(velocity, dtype=float)
    h = float(resolution)
    i0, i1, _, _ = _window(contact, h, start + v.shape[-1] - 1)
    if start > i0:
        raise ValueError(f"start={start!r}: after the window's first node {i0}")
    dt = cell_times(v[..., :i1 + 1 - start], h)
    # The time to the window's start, then cell by cell.
    lead = np.sum(dt[..., :i0 - start], axis=-1, keepdims=True)
    lead += np.asarray(time, dtype=float)[..., None]
    t = np.cumsum(np.concatenate([lead, dt[..., i0 - start:]], axis=-1), axis=-1)
    return v[..., i0 - start:i1 + 1 - start], t


@dataclass(frozen=True)
class _Parts:
    """What every Psi here starts from: the window (its first cell ``i0``, the cells' starts
    ``s0`` and masses), its node speeds ``v``, its cells' force intervals [lo, hi] and shares of
    Psi{S} ``cells``."""

    i0: int
    s0: np.ndarray
    mass: np.ndarray
    v: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    cells: np.ndarray


def _window_parts(vw: np.ndarray, tw: np.ndarray, h: float, steps: int, contact: ContactDistribution,
                  impact: ImpactModel, tau_max: float, f_max: float, bounds: bool = False) -> _Parts:
    """The :class:`_Parts` of profiles of ``steps`` cells given by their :func:`window_nodes`
    (``bounds``: ``cells`` the lower and upper bounds of :func:`_integral`)."""
    i0, _, s0, mass = _window(contact, h, steps)
    u_time = _time_fraction(vw, tw, h, tau_max)
    if not impact.noisy:
        f_lo, f_hi = _force_interval(vw, impact.safe_velocity(f_max))
    else:
        f_lo, f_hi = np.zeros_like(u_time), np.ones_like(u_time)
    cells = _integral(vw, h, f_lo, np.minimum(f_hi, u_time), s0, mass, contact, impact, f_max, bounds)
    return _Parts(i0, s0, mass, vw, f_lo, f_hi, cells)


def _success_parts(v: np.ndarray, h: float, contact: ContactDistribution, impact: ImpactModel, tau_max: float,
                   f_max: float) -> _Parts:
    return _window_parts(*window_nodes(v, h, contact), h, v.shape[-1] - 1, contact, impact, tau_max, f_max)


def window_success(speeds: np.ndarray, times: np.ndarray, resolution: float, steps: int,
                   contact: ContactDistribution, impact: ImpactModel, tau_max: float, f_max: float) -> np.ndarray:
    """Psi{S} (batch shape) of profiles of ``steps`` cells given by their :func:`window_nodes`:
    :func:`success_probability`, in two steps."""
    _check_limits(tau_max, f_max)
    parts = _window_parts(np.asarray(speeds, dtype=float), np.asarray(times, dtype=float), float(resolution), steps,
                          contact, impact, tau_max, f_max)
    return np.clip(parts.cells.sum(axis=-1), 0.0, 1.0)


def window_bounds(speeds: np.ndarray, times: np.ndarray, resolution: float, steps: int, contact: ContactDistribution,
                  impact: ImpactModel, tau_max: float, f_max: float) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper): bounds on :func:`window_success` of the same profiles, for less work: each
    cell that it integrates by its mass times the smaller and the larger P(F <= f_max) at its
    ends (its quadrature's nodes and weights keep it between them), widened by 1e-12 relative
    and 1e-15 for rounding."""
    _check_limits(tau_max, f_max)
    low, high = _window_parts(np.asarray(speeds, dtype=float), np.asarray(times, dtype=float), float(resolution),
                              steps, contact, impact, tau_max, f_max, bounds=True).cells
    low, high = low.sum(axis=-1), high.sum(axis=-1)
    return low * (1.0 - 1e-12) - 1e-15, high * (1.0 + 1e-12) + 1e-15


def event_probabilities(velocity: np.ndarray, resolution: float, contact: ContactDistribution,
                        impact: ImpactModel, tau_max: float, f_max: float) -> EventProbabilities:
    """Psi{S}, Psi{TT}, Psi{IM}, Psi{F|IM}, Psi{F}, Psi{C0} of the profile(s) ``velocity`` (module docstring).

    ``velocity`` [m/s]: node speeds (..., N + 1) on the grid s_i = i * resolution [m], starting
    at the tool's start; ``tau_max`` [s] > 0, ``f_max`` [N] > 0.
    """
    v = _check_profile(velocity, tau_max, f_max)
    h = float(resolution)
    parts = _success_parts(v, h, contact, impact, tau_max, f_max)
    success = parts.cells.sum(axis=-1)
    f_and_im = _integral(parts.v, h, parts.lo, parts.hi, parts.s0, parts.mass, contact, impact, f_max).sum(axis=-1)
    length = h * (v.shape[-1] - 1)
    t = np.concatenate([np.zeros(v.shape[:-1] + (1,)), np.cumsum(cell_times(v, h), axis=-1)], axis=-1)
    s_tau = h * _time_fraction(v, t, h, tau_max).sum(axis=-1)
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
    """Psi{S} split by where contact happens: each cell's share (..., N), 0 outside the window
    (module docstring); their sum is :func:`success_probability` (a start in contact is no share of it)."""
    v = np.asarray(velocity, dtype=float)
    parts = _success_parts(v, float(resolution), contact, impact, tau_max, f_max)
    cells = np.zeros(v.shape[:-1] + (v.shape[-1] - 1,))
    cells[..., parts.i0:parts.i0 + parts.cells.shape[-1]] = parts.cells
    return cells


def success_probability(velocity: np.ndarray, resolution: float, contact: ContactDistribution,
                        impact: ImpactModel, tau_max: float, f_max: float) -> np.ndarray | float:
    """Psi{S} of the profile(s) ``velocity``, the same value as ``event_probabilities(...).success``
    for about half the work (the other events are not computed)."""
    v = _check_profile(velocity, tau_max, f_max)
    h = float(resolution)
    success = window_success(*window_nodes(v, h, contact), h, v.shape[-1] - 1, contact, impact, tau_max, f_max)
    return float(success) if v.ndim == 1 else success
