"""1-D Fokker-Planck (forward Kolmogorov) solver, independent of the SDE schemes.

For the scalar Ito SDE dX = a(X) ds + b(X) dW (s: the path length [m] indexing W, as for eq. 1
and eq. 5) the density p(x, s) obeys

    dp/ds = -d/dx (a(x) p) + 1/2 d^2/dx^2 (b(x)^2 p)  =  -dJ/dx,
    J = a p - 1/2 d/dx (b^2 p).

Discretisation: finite volumes on a uniform grid of cells (the unknowns are cell averages),
the flux J on each interface from the neighbouring cells (central for drift, the derivative
of b^2 p as a difference of the cell values), zero flux through the two outer walls.  Every
column of the resulting tridiagonal matrix sums to zero, so theta-scheme steps (Crank-Nicolson,
theta = 1/2, by default; implicit Euler, theta = 1) conserve the mass to round-off.
Rannacher start-up (the first Crank-Nicolson steps replaced by pairs of implicit half steps)
damps the oscillations a narrow or point initial density excites.

The grid must be wide enough: after the solve the mass in the outer 2 % of cells on either side
must stay below ``boundary_tol``, else ``ValueError`` (widen x_min / x_max).  A constant drift
can be followed by a moving grid (``frame_velocity``) so that the cells need only cover the
spread, not the travel.

For the environment SDE with a state-dependent sigma_w (the case the paper could not solve)
in 1-D: a = the commanded direction (+-1), b^2 = sigma_m^2 + sigma_w(x)^2.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy import linalg, special

from .checks import check_positive_int

__all__ = [
    "FokkerPlanckResult",
    "gaussian_cell_averages",
    "solve_fokker_planck",
]

Coefficient = float | Callable[[np.ndarray], np.ndarray]


def _finite(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)):
        raise ValueError(f"{name} must be a finite real number, got {value!r}")
    return float(value)


def _coefficient_values(coef: Coefficient, x: np.ndarray, name: str, *, non_negative: bool) -> np.ndarray:
    if callable(coef):
        out = np.asarray(coef(x), dtype=float)
        if out.shape == ():
            out = np.full(x.shape, float(out))
    else:
        out = np.full(x.shape, _finite(coef, name))
    if out.shape != x.shape:
        raise ValueError(f"{name}(x) returned shape {out.shape} for x of shape {x.shape}")
    bad = ~np.isfinite(out) | ((out < 0.0) if non_negative else False)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise ValueError(f"{name}(x) must be finite{' and >= 0' if non_negative else ''}, "
                         f"got {float(out[k])!r} at x = {float(x[k])!r}")
    return out


def _boundary_tols(value: Any) -> tuple[float | None, float | None]:
    pair = value if isinstance(value, tuple) else (value, value)
    if len(pair) != 2:
        raise ValueError(f"boundary_tol must be a number, None or a pair of them, got {value!r}")
    out = []
    for v in pair:
        if v is None:
            out.append(None)
        else:
            f = _finite(v, "boundary_tol")
            if f < 0.0:
                raise ValueError(f"boundary_tol must be >= 0, got {value!r}")
            out.append(f)
    return out[0], out[1]


def gaussian_cell_averages(edges: np.ndarray, mean: float, std: float) -> np.ndarray:
    """Cell averages of the N(mean, std^2) density on cells with the given edges (exact, by CDF).

    ``std`` = 0 gives the point mass at ``mean`` (all of it in the cell that holds it).
    """
    e = np.asarray(edges, dtype=float)
    m = _finite(mean, "mean")
    sd = _finite(std, "std")
    if sd < 0.0:
        raise ValueError(f"std must be >= 0, got {std!r}")
    width = np.diff(e)
    if sd == 0.0:
        out = np.zeros(len(width))
        k = int(np.clip(np.searchsorted(e, m, side="right") - 1, 0, len(width) - 1))
        out[k] = 1.0 / width[k]
        return out
    cdf = special.ndtr((e - m) / sd)
    return np.diff(cdf) / width


@dataclass(frozen=True)
class FokkerPlanckResult:
    """Densities p(x, s) as cell averages.

    ``s`` (K,): the recorded path lengths [m]; ``edges`` (K, N+1) and ``centres`` (K, N): the
    cells at each record (they move with ``frame_velocity``); ``p`` (K, N): cell averages [1/m].
    """

    s: np.ndarray
    edges: np.ndarray
    centres: np.ndarray
    p: np.ndarray

    @property
    def width(self) -> float:
        return float(self.edges[0, 1] - self.edges[0, 0])

    def mass(self, k: int = -1) -> float:
        return float(np.sum(self.p[k]) * self.width)

    def moment(self, order: int, k: int = -1) -> float:
        """Raw moment E[X^order] of the smooth density the cell averages represent.

        Midpoint sums of cell averages are off by O(h^2): int f p = sum h P_i (f(x_i) -
        h^2 f''(x_i) / 24) + O(h^4), the correction applied here (for x^2 it is -h^2/12).
        """
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 0:
            raise ValueError(f"order must be a non-negative integer, got {order!r}")
        x = self.centres[k]
        f = x**order
        if order >= 2:
            f = f - self.width**2 * order * (order - 1) * x ** (order - 2) / 24.0
        return float(np.sum(f * self.p[k]) * self.width / self.mass(k))

    def mean(self, k: int = -1) -> float:
        return self.moment(1, k)

    def variance(self, k: int = -1) -> float:
        """Variance (with the h^2/12 correction of :meth:`moment`), about the mean."""
        mu = self.mean(k)
        second = np.sum((self.centres[k] - mu) ** 2 * self.p[k]) * self.width / self.mass(k)
        return float(second - self.width**2 / 12.0)

    def cdf(self, x: Any, k: int = -1) -> np.ndarray:
        """CDF of the piecewise-constant density (exact for it: linear between cell edges)."""
        cum = np.concatenate([[0.0], np.cumsum(self.p[k]) * self.width])
        return np.interp(np.asarray(x, dtype=float), self.edges[k], cum, left=0.0, right=cum[-1])

    def bin_probabilities(self, bin_edges: Any, k: int = -1) -> np.ndarray:
        """Probabilities of the bins [bin_edges[j], bin_edges[j+1])."""
        return np.diff(self.cdf(bin_edges, k))

    def density(self, x: Any, k: int = -1) -> np.ndarray:
        """p at arbitrary x: linear interpolation between cell centres, 0 outside the grid."""
        return np.interp(np.asarray(x, dtype=float), self.centres[k], self.p[k], left=0.0, right=0.0)


def _operator(centres: np.ndarray, h: float, drift: np.ndarray, diff2: np.ndarray) -> np.ndarray:
    """Banded (3, N) form of A with dP/ds = A P; ``drift`` at the N-1 interior interfaces,
    ``diff2`` = b^2 at the N cell centres."""
    n = len(centres)
    # Flux through interface i+1/2: J = alpha_i P_i + beta_i P_{i+1}.
    alpha = 0.5 * drift + 0.5 * diff2[:-1] / h
    beta = 0.5 * drift - 0.5 * diff2[1:] / h
    diag = np.zeros(n)
    diag[:-1] -= alpha / h
    diag[1:] += beta / h
    ab = np.zeros((3, n))
    ab[0, 1:] = -beta / h   # A[i, i+1]
    ab[1] = diag            # A[i, i]
    ab[2, :-1] = alpha / h  # A[i+1, i]
    return ab


def _banded_matvec(ab: np.ndarray, p: np.ndarray) -> np.ndarray:
    out = ab[1] * p
    out[:-1] += ab[0, 1:] * p[1:]
    out[1:] += ab[2, :-1] * p[:-1]
    return out


class _Settings(NamedTuple):
    """:func:`solve_fokker_planck`'s arguments, checked."""

    x_min: float
    x_max: float
    n_cells: int
    length: float
    n_steps: int
    theta: float
    rannacher_steps: int
    frame_velocity: float
    record_every: int
    boundary_tols: tuple[float | None, float | None]


def _checked_settings(x_min: Any, x_max: Any, n_cells: Any, length: Any, n_steps: Any, sigma: Any, drift: Any,
                      theta: Any, rannacher_steps: Any, frame_velocity: Any, record_every: Any,
                      boundary_tol: Any) -> _Settings:
    """The arguments of :func:`solve_fokker_planck` checked, in order (ValueError naming the first bad one)."""
    lo, hi = _finite(x_min, "x_min"), _finite(x_max, "x_max")
    if not hi > lo:
        raise ValueError(f"x_max must exceed x_min, got x_min = {x_min!r}, x_max = {x_max!r}")
    n = check_positive_int(n_cells, "n_cells")
    if n < 3:
        raise ValueError(f"n_cells must be >= 3, got {n_cells!r}")
    total = _finite(length, "length")
    if total < 0.0:
        raise ValueError(f"length must be >= 0, got {length!r}")
    steps = check_positive_int(n_steps, "n_steps")
    th = _finite(theta, "theta")
    if not 0.5 <= th <= 1.0:
        raise ValueError(f"theta must lie in [0.5, 1] (unconditionally stable), got {theta!r}")
    if isinstance(rannacher_steps, bool) or not isinstance(rannacher_steps, (int, np.integer)) or rannacher_steps < 0:
        raise ValueError(f"rannacher_steps must be a non-negative integer, got {rannacher_steps!r}")
    c = _finite(frame_velocity, "frame_velocity")
    every = steps if record_every is None else check_positive_int(record_every, "record_every")
    tols = _boundary_tols(boundary_tol)
    if not (callable(sigma) or isinstance(sigma, (int, float, np.integer, np.floating))) or isinstance(sigma, bool):
        raise ValueError(f"sigma must be a number or a callable, got {sigma!r}")
    if not (callable(drift) or isinstance(drift, (int, float, np.integer, np.floating))) or isinstance(drift, bool):
        raise ValueError(f"drift must be a number or a callable, got {drift!r}")
    return _Settings(lo, hi, n, total, steps, th, int(rannacher_steps), c, every, tols)


def _initial_cell_averages(p0: Callable[[np.ndarray], np.ndarray] | np.ndarray, centres: np.ndarray,
                           h: float) -> np.ndarray:
    """The cell averages of ``p0`` on cells of width ``h``: a callable's by 3-point Gauss-Legendre,
    an array as given (checked)."""
    if callable(p0):
        nodes, weights = np.polynomial.legendre.leggauss(3)
        pts = centres[:, None] + 0.5 * h * nodes[None, :]
        vals = _coefficient_values(p0, pts.ravel(), "p0", non_negative=True).reshape(pts.shape)
        return 0.5 * vals @ weights
    p = np.asarray(p0, dtype=float).copy()
    if p.shape != (len(centres),) or not np.all(np.isfinite(p)) or np.any(p < 0.0):
        raise ValueError(f"p0 must be {len(centres)} finite non-negative cell averages, got shape {p.shape}")
    return p


class _ThetaStep:
    """One theta-scheme step of dP/ds = A P on the cells of ``edges0`` (width ``h``) moving as
    x + ``frame_velocity`` s: A from the coefficients at mid-step, or once when the cells stay put."""

    def __init__(self, edges0: np.ndarray, centres0: np.ndarray, h: float, sigma: Coefficient, drift: Coefficient,
                 frame_velocity: float) -> None:
        self.edges0, self.centres0, self.h = edges0, centres0, h
        self.sigma, self.drift, self.c = sigma, drift, frame_velocity
        self.fixed = None if frame_velocity != 0.0 else self.operator_at(0.0)

    def operator_at(self, s: float) -> np.ndarray:
        """A at path length ``s`` (banded), the drift taken relative to the moving cells."""
        shift = self.c * s
        interfaces = self.edges0[1:-1] + shift
        a = _coefficient_values(self.drift, interfaces, "drift", non_negative=False) - self.c
        b = _coefficient_values(self.sigma, self.centres0 + shift, "sigma", non_negative=True)
        return _operator(self.centres0, self.h, a, b**2)

    def __call__(self, p: np.ndarray, s: float, dt: float, theta: float) -> np.ndarray:
        """``p`` at s + ``dt`` from ``p`` at s: (I - theta dt A) P' = (I + (1 - theta) dt A) P."""
        ab = self.fixed if self.fixed is not None else self.operator_at(s + 0.5 * dt)
        rhs = p + (1.0 - theta) * dt * _banded_matvec(ab, p) if theta < 1.0 else p.copy()
        lhs = -theta * dt * ab
        lhs[1] += 1.0
        return linalg.solve_banded((1, 1), lhs, rhs, check_finite=False)


def _march(p: np.ndarray, step: _ThetaStep, cfg: _Settings) -> tuple[list[float], list[np.ndarray], list[float]]:
    """``cfg.n_steps`` steps from the cell averages ``p`` (the first ``rannacher_steps`` of a
    Crank-Nicolson run as pairs of implicit half steps): (path lengths, cell averages, grid
    shifts) at s = 0, every ``record_every`` steps and at the end."""
    ds = cfg.length / cfg.n_steps
    rec_s, rec_p, rec_shift = [0.0], [p.copy()], [0.0]
    s = 0.0
    for k in range(cfg.n_steps):
        if k < cfg.rannacher_steps and cfg.theta < 1.0:
            p = step(p, s, 0.5 * ds, 1.0)
            p = step(p, s + 0.5 * ds, 0.5 * ds, 1.0)
        else:
            p = step(p, s, ds, cfg.theta)
        s = (k + 1) * ds
        if (k + 1) % cfg.record_every == 0 or k + 1 == cfg.n_steps:
            rec_s.append(s)
            rec_p.append(p.copy())
            rec_shift.append(cfg.frame_velocity * s)
    return rec_s, rec_p, rec_shift


def _check_tails(result: FokkerPlanckResult, h: float, cfg: _Settings, boundary_tol: Any) -> None:
    """ValueError when a record holds more than its ``boundary_tol`` share of the mass in the
    outer 2 % of cells on a side: the grid is too narrow there."""
    edge_cells = max(1, int(math.ceil(0.02 * cfg.n_cells)))
    for j in range(len(result.s)):
        mass = result.mass(j)
        tails = (np.sum(result.p[j, :edge_cells]) * h, np.sum(result.p[j, -edge_cells:]) * h)
        for side, tail, limit in zip(("x_min", "x_max"), tails, cfg.boundary_tols):
            if limit is not None and mass > 0.0 and tail > limit * mass:
                raise ValueError(f"grid [x_min, x_max] = [{cfg.x_min!r}, {cfg.x_max!r}] too narrow at {side}: mass "
                                 f"{tail:.3g} in the outer cells at s = {result.s[j]:.6g} exceeds "
                                 f"boundary_tol = {boundary_tol!r}")


def solve_fokker_planck(
    p0: Callable[[np.ndarray], np.ndarray] | np.ndarray,
    x_min: float,
    x_max: float,
    n_cells: int,
    length: float,
    n_steps: int,
    sigma: Coefficient,
    drift: Coefficient = 0.0,
    *,
    theta: float = 0.5,
    rannacher_steps: int = 2,
    frame_velocity: float = 0.0,
    record_every: int | None = None,
    boundary_tol: float | None | tuple[float | None, float | None] = 1e-6,
) -> FokkerPlanckResult:
    """Solve dp/ds = -d/dx (a p) + 1/2 d^2/dx^2 (sigma^2 p) for s in [0, length] [m].

    ``p0``: the initial density, a callable of x (cell averages by 3-point Gauss-Legendre) or
    an array of ``n_cells`` cell averages; ``sigma`` (b, [m^(1/2)]) and ``drift`` (a, [-], per
    unit path length): constants or vectorised callables of x.  ``x_min``, ``x_max`` [m]: the
    grid at s = 0; with ``frame_velocity`` c the grid moves as x + c s.  ``theta``: 1/2
    Crank-Nicolson, 1 implicit Euler.  ``record_every``: keep every k-th step (always s = 0
    and the last); None keeps the first and last.  ``boundary_tol``: the largest mass fraction
    allowed in the outer 2 % of cells, one value or (left, right); None skips a side (a natural
    boundary such as x = 0 for sigma(x) = k x, where the wall is physical).
    """
    cfg = _checked_settings(x_min, x_max, n_cells, length, n_steps, sigma, drift, theta, rannacher_steps,
                            frame_velocity, record_every, boundary_tol)
    h = (cfg.x_max - cfg.x_min) / cfg.n_cells
    edges0 = cfg.x_min + h * np.arange(cfg.n_cells + 1)
    centres0 = 0.5 * (edges0[:-1] + edges0[1:])
    p = _initial_cell_averages(p0, centres0, h)
    rec_s, rec_p, rec_shift = _march(p, _ThetaStep(edges0, centres0, h, sigma, drift, cfg.frame_velocity), cfg)
    shifts = np.asarray(rec_shift)
    result = FokkerPlanckResult(
        s=np.asarray(rec_s),
        edges=edges0[None, :] + shifts[:, None],
        centres=centres0[None, :] + shifts[:, None],
        p=np.asarray(rec_p),
    )
    _check_tails(result, h, cfg, boundary_tol)
    return result
