"""Control uncertainty: the SDE of eq. 1 and the classical velocity cone of Fig. 1.

Convention (docs/ARCHITECTURE.md): ``sigma_m`` [m^(1/2)], eq. 1

    dq^m = dq^c + sigma_m dW^m,

with the Wiener process W^m indexed by the **commanded path length** s [m] (not by time), per
axis, sigma_m diagonal (a scalar, or one value per axis).  Hence, started from q^m_0 = q^c_0,
q^m(s) ~ N(q^c(s), sigma_m^2 s) per axis (eq. 3), and a measurement with sensor std dev
sigma_c [m] has variance sigma_c^2 + sigma_m^2 s (eq. 4 in our convention).

Where the paper is inconsistent:

* eq. 4 writes ``sigma^c`` for a *variance*; we keep ``sigma_c`` a std dev and square it
  (convert the paper's number with ``sensor.paper_variance_to_sigma_c``).
* eq. 3 uses q^c_t - q^c_0, the signed 1-D displacement; in n-D it is the commanded path length
  s = integral ||dq^c|| (what the paper measured along its circles).
* eq. 12 of the appendix (the transition density) has sigma^m unsquared in both the normaliser
  and the exponent and its eq. 10 lacks the diffusion coefficient; eq. 3, which it is said to
  give, has sigma^m squared.  We follow eq. 3.
* The peg-in-hole section (eq. 7) adds ``sigma^m ||v|| dt`` to a variance and its density
  drops sigma^m altogether; see ``model.paper_peg_sigma_m_to_sigma_m``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import special

from .checks import check_array, check_points, check_positive_int, check_rng, check_sigma, check_sigma_vector

__all__ = [
    "ControlModel",
    "UniformConeModel",
    "ball_projection_cdf",
    "ball_projection_pdf",
    "control_density",
    "control_variance",
    "measured_variance",
]


# --------------------------------------------------------------------------- equations


def control_variance(path_length: Any, sigma_m: Any) -> np.ndarray:
    """Variance [m^2] of q^m - q^c after commanded path length s [m]: sigma_m^2 s (eq. 3).

    ``sigma_m`` [m^(1/2)] scalar or per axis; broadcasts as path_length[..., None] * sigma_m^2
    for a per-axis sigma_m, elementwise for a scalar.
    """
    s = check_array(path_length, "path_length")
    if np.any(s < 0.0):
        raise ValueError(f"path_length must be non-negative, got {path_length!r}")
    sig = check_sigma_vector(sigma_m, "sigma_m")
    return s * sig**2 if sig.ndim == 0 else s[..., None] * sig**2


def control_density(q: Any, q_c: Any, path_length: float, sigma_m: Any) -> np.ndarray:
    """Eq. 3: density of q^m after commanded path length s, started at q^m_0 = q^c_0.

    psi(q) = prod_i 1 / (sqrt(2 pi) sigma_m,i sqrt(s)) exp(-(q_i - q^c_i)^2 / (2 sigma_m,i^2 s))

    ``q`` (..., n) or scalar points [m], ``q_c`` = q^c(s) the commanded position [m] (n,) or
    scalar, ``path_length`` s > 0 [m] (the paper's q^c_t - q^c_0), ``sigma_m`` [m^(1/2)] > 0,
    scalar or per axis.  Diagonal sigma_m: the axes are independent (appendix A).
    """
    s = check_sigma(path_length, "path_length")
    sig = check_sigma_vector(sigma_m, "sigma_m")
    if s == 0.0 or np.any(sig == 0.0):
        raise ValueError(f"the density needs path_length > 0 and sigma_m > 0, got {path_length!r}, {sigma_m!r}")
    centre = check_array(q_c, "q_c", ndim=(0, 1))
    pts = check_array(q, "q")
    if centre.ndim == 1:
        pts = check_array(q, "q", last_dim=centre.shape[0])
        if sig.ndim == 1 and sig.shape[0] != centre.shape[0]:
            raise ValueError(f"sigma_m has {sig.shape[0]} axes, q_c has {centre.shape[0]}")
    elif sig.ndim == 1:
        raise ValueError(f"per-axis sigma_m {sigma_m!r} needs a vector q_c, got {q_c!r}")
    var = sig**2 * s
    log_pdf = -0.5 * (pts - centre) ** 2 / var - 0.5 * np.log(2.0 * math.pi * var)
    return np.exp(np.sum(log_pdf, axis=-1) if centre.ndim == 1 else log_pdf)


def measured_variance(path_length: Any, sigma_c: Any, sigma_m: Any) -> np.ndarray:
    """Eq. 4 in our convention: variance [m^2] of a measured position after path length s [m],

        sigma_t^2 = sigma_c^2 + sigma_m^2 s,

    ``sigma_c`` a std dev [m] (the paper's ``sigma^c`` is this squared), ``sigma_m`` [m^(1/2)];
    both scalar or per axis (broadcast together as in :func:`control_variance`).
    """
    sig_c = check_sigma_vector(sigma_c, "sigma_c")
    sig_m = check_sigma_vector(sigma_m, "sigma_m")
    if sig_c.ndim == 1 and sig_m.ndim == 1 and sig_c.shape != sig_m.shape:
        raise ValueError(f"sigma_c has {sig_c.shape[0]} axes, sigma_m has {sig_m.shape[0]}")
    s = check_array(path_length, "path_length")
    if np.any(s < 0.0):
        raise ValueError(f"path_length must be non-negative, got {path_length!r}")
    if sig_c.ndim == 1 or sig_m.ndim == 1:
        s = s[..., None]
    return sig_c**2 + sig_m**2 * s


# --------------------------------------------------------------------------- SDE model


class ControlModel:
    """Eq. 1, dq^m = dq^c + sigma_m dW^m with W^m indexed by commanded path length.

    ``sigma_m`` [m^(1/2)]: a scalar (isotropic) or one value per axis (diagonal sigma^m).
    """

    def __init__(self, sigma_m: float | Sequence[float]) -> None:
        self.sigma_m: np.ndarray = check_sigma_vector(sigma_m, "sigma_m")

    def _check_dim(self, dim: int, name: str) -> None:
        if self.sigma_m.ndim == 1 and dim != self.sigma_m.shape[0]:
            raise ValueError(f"{name} = {dim} does not match sigma_m's {self.sigma_m.shape[0]} axes")

    def perturb(self, dq_c: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One Euler-Maruyama increment of eq. 1 (exact, the coefficients being constant):

            dq^m = dq^c + sigma_m sqrt(||dq^c||) xi,  xi ~ N(0, I),

        since the increment of W^m over a commanded path length ||dq^c|| is N(0, ||dq^c|| I).
        ``dq_c`` [m], shape (n,) or a batch (..., n) (one independent increment per row).
        """
        check_rng(rng)
        inc, scalar = check_points(dq_c, "dq_c")
        self._check_dim(inc.shape[-1], "dq_c.shape[-1]")
        ds = np.linalg.norm(inc, axis=-1, keepdims=True)
        out = inc + self.sigma_m * np.sqrt(ds) * rng.standard_normal(inc.shape)
        return out.reshape(()) if scalar else out

    def variance(self, path_length: Any, dim: int | None = None) -> np.ndarray:
        """Per-axis variance sigma_m^2 s [m^2] after commanded path length s [m].

        Shape: path_length's shape, with a trailing axis of size n for a per-axis sigma_m or
        when ``dim`` is given.
        """
        if dim is not None:
            self._check_dim(check_positive_int(dim, "dim"), "dim")
            sig = np.broadcast_to(self.sigma_m, (int(dim),))
            return control_variance(path_length, sig)
        return control_variance(path_length, self.sigma_m)

    def density(self, q: Any, q_c: Any, path_length: float) -> np.ndarray:
        """Eq. 3 with this model's sigma_m (see :func:`control_density`)."""
        return control_density(q, q_c, path_length, self.sigma_m)

    def __repr__(self) -> str:
        return f"ControlModel(sigma_m={self.sigma_m.tolist()!r})"


# --------------------------------------------------------------------------- classical cone


def ball_projection_pdf(x: Any, dim: int) -> np.ndarray:
    """Density of one coordinate of a point uniform in the unit ball of R^dim.

    f(x) = (1 - x^2)^((dim-1)/2) / B(1/2, (dim+1)/2) on [-1, 1]; variance 1 / (dim + 2).
    """
    d = check_positive_int(dim, "dim")
    xs = np.asarray(x, dtype=float)
    norm = special.beta(0.5, (d + 1) / 2.0)
    inside = np.abs(xs) <= 1.0
    return np.where(inside, np.clip(1.0 - xs**2, 0.0, None) ** ((d - 1) / 2.0) / norm, 0.0)


def ball_projection_cdf(x: Any, dim: int) -> np.ndarray:
    """CDF of :func:`ball_projection_pdf`: (X + 1)/2 ~ Beta((dim+1)/2, (dim+1)/2).
    """
    d = check_positive_int(dim, "dim")
    xs = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
    a = (d + 1) / 2.0
    return special.betainc(a, a, (xs + 1.0) / 2.0)


def _unit_ball(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Points uniform in the unit ball of R^shape[-1]: isotropic direction, radius U^(1/n)."""
    g = rng.standard_normal(shape)
    norm = np.linalg.norm(g, axis=-1, keepdims=True)
    norm[norm == 0.0] = 1.0
    radius = rng.random(shape[:-1] + (1,)) ** (1.0 / shape[-1])
    return g / norm * radius


class UniformConeModel:
    """The classical velocity cone of Fig. 1: v^m = v^c + ||v^c|| epsilon u, u ~ U(unit ball).

    ``u`` is drawn once per move and kept: all positions of one move lie on one ray of the cone
    B(q_0, v^c, epsilon) (apex half-angle arcsin(epsilon)).  A new ``u`` is drawn by
    :meth:`begin_move`, or automatically when the commanded direction turns by more than
    ``direction_tolerance`` [rad] (or the dimension / batch shape changes).  Batches (..., n) get
    one ``u`` per row.  The lateral displacement after path length L is L epsilon u_perp, with
    variance L^2 epsilon^2 / (n + 2): growing like L^2, not like L as eq. 1's, and bounded.
    """

    def __init__(self, epsilon: float, direction_tolerance: float = 1e-6) -> None:
        self.epsilon: float = check_sigma(epsilon, "epsilon")
        if self.epsilon >= 1.0:
            # epsilon >= 1 puts the origin inside the velocity ball: no cone (arcsin undefined).
            raise ValueError(f"epsilon must be < 1 for a cone, got {epsilon!r}")
        self.direction_tolerance: float = check_sigma(direction_tolerance, "direction_tolerance")
        self._u: np.ndarray | None = None
        self._direction: np.ndarray | None = None

    @classmethod
    def matched(cls, sigma_m: float, reference_length: float, dim: int = 3,
                direction_tolerance: float = 1e-6) -> UniformConeModel:
        """The epsilon whose lateral variance at ``reference_length`` L [m] equals sigma_m^2 L.

        L^2 epsilon^2 E[u_x^2] = sigma_m^2 L with E[u_x^2] = 1/(dim + 2) for the unit ball, so
        epsilon = sigma_m sqrt((dim + 2) / L).
        """
        sig = check_sigma(sigma_m, "sigma_m")
        length = check_sigma(reference_length, "reference_length")
        if length == 0.0:
            raise ValueError(f"reference_length must be positive, got {reference_length!r}")
        d = check_positive_int(dim, "dim")
        return cls(sig * math.sqrt((d + 2) / length), direction_tolerance)

    def begin_move(self, rng: np.random.Generator, shape: tuple[int, ...] | None = None) -> None:
        """Start a new move: a fresh ``u`` at the next :meth:`perturb` (or now, given ``shape``)."""
        check_rng(rng)
        self._direction = None
        if shape is None:
            self._u = None
        else:
            self._u = _unit_ball(tuple(int(k) for k in shape), rng)

    def perturb(self, dq_c: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Effective increment dq^c + ||dq^c|| epsilon u [m] for ``dq_c`` of shape (n,) or (..., n)."""
        check_rng(rng)
        inc = check_array(dq_c, "dq_c")
        if inc.ndim == 0:
            raise ValueError(f"dq_c must be a vector (..., n), got the scalar {dq_c!r}")
        if self._u is None or self._u.shape != inc.shape:
            self._u = _unit_ball(inc.shape, rng)
            self._direction = None
        norm = np.linalg.norm(inc, axis=-1, keepdims=True)
        moving = norm[..., 0] > 0.0
        direction = np.where(norm > 0.0, inc / np.where(norm > 0.0, norm, 1.0), 0.0)
        if self._direction is not None:
            cosang = np.clip(np.sum(direction * self._direction, axis=-1), -1.0, 1.0)
            known = np.linalg.norm(self._direction, axis=-1) > 0.0
            turned = moving & known & (np.arccos(cosang) > self.direction_tolerance)
            if np.any(turned):
                fresh = _unit_ball(inc.shape, rng)
                self._u = np.where(turned[..., None], fresh, self._u)
            # A zero command keeps the direction of the move it interrupts.
            self._direction = np.where(moving[..., None], direction, self._direction)
        else:
            self._direction = direction
        return inc + norm * self.epsilon * self._u

    def __repr__(self) -> str:
        return f"UniformConeModel(epsilon={self.epsilon!r})"
