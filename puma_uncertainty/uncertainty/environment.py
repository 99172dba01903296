"""Environment uncertainty: eq. 5, dq^w = dq^m + sigma^w(q) dW^w.

Convention (docs/ARCHITECTURE.md): ``sigma_w`` [m^(1/2)] like ``sigma_m``, W^w indexed by path
length s [m], per axis, independent axes; the variance grows as integral sigma_w(q)^2 ds.
``sigma_w0`` [m] is the initial standard deviation (the paper's sigma^w_{q_0^0}).

The paper's eq. 5 makes sigma^w a function of the **nominal** position q^0, which is
deterministic, so q^w - q^m is Gaussian with variance sigma_w0^2 + integral sigma_w(q^0(s))^2 ds
along the nominal path (:func:`path_integral_sigma_w2`, :class:`EnvironmentModel`).  The paper
stops there ("we do not have software tools to solve for a non-constant case yet"); a
sigma_w of the **actual**, random position q^w is solved numerically in ``model.py`` (SDE
schemes) and ``fokker_planck.py`` (density), both evaluating sigma_w through
:class:`EnvironmentSigma`.

:class:`EnvironmentModel` is the static use for a fixture: its real position differs from the
nominal one by an offset whose per-axis variance is sigma_w0^2 plus the path integral of
sigma_w^2 along the straight segment from the point where the environment was sensed (best
known) to the fixture's nominal point.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, Union

import numpy as np
from scipy import integrate

from .checks import check_array, check_rng, check_sigma

__all__ = [
    "EnvironmentModel",
    "EnvironmentSigma",
    "SigmaWLike",
    "path_integral_sigma_w2",
    "segment_integral_sigma_w2",
]

SigmaWLike = Union[float, Callable[[np.ndarray], float], "EnvironmentSigma"]


class EnvironmentSigma:
    """sigma_w [m^(1/2)]: a constant or a function of a position q [m], checked at each call.

    ``sigma_w``: a finite non-negative number, or a callable q -> sigma_w(q).  With
    ``vectorized=True`` the callable takes a batch (m, n) and returns shape (m,); otherwise it
    is called once per point (n,) and must return a real scalar.  ``derivative`` (optional,
    same calling convention, returning (m, n) or (n,)): the gradient d sigma_w / dq, used by the
    Milstein scheme; without it central finite differences with relative step ``fd_step``.
    Every returned value must be finite and >= 0, else ``ValueError`` names ``name``, the value
    and the point.
    """

    def __init__(self, sigma_w: Any, *, vectorized: bool = False,
                 derivative: Callable[[np.ndarray], Any] | None = None,
                 fd_step: float = 6e-6, name: str = "sigma_w") -> None:
        self.name = name
        self.vectorized = bool(vectorized)
        self.fd_step = check_sigma(fd_step, "fd_step")
        if self.fd_step == 0.0:
            raise ValueError(f"fd_step must be positive, got {fd_step!r}")
        if derivative is not None and not callable(derivative):
            raise ValueError(f"derivative must be callable or None, got {derivative!r}")
        self._derivative = derivative
        if isinstance(sigma_w, EnvironmentSigma):
            raise ValueError(f"{name}: wrap a number or a callable, not an EnvironmentSigma")
        if callable(sigma_w):
            self.constant: float | None = None
            self._fn: Callable[[np.ndarray], Any] | None = sigma_w
        else:
            self.constant = check_sigma(sigma_w, name)
            self._fn = None

    @classmethod
    def of(cls, sigma_w: SigmaWLike, name: str = "sigma_w") -> EnvironmentSigma:
        """``sigma_w`` itself if already an :class:`EnvironmentSigma`, else wrapped (non-vectorized)."""
        if isinstance(sigma_w, EnvironmentSigma):
            return sigma_w
        if not callable(sigma_w) and (isinstance(sigma_w, bool)
                                      or not isinstance(sigma_w, (int, float, np.integer, np.floating))):
            raise ValueError(f"{name} must be a non-negative number or a callable, got {sigma_w!r}")
        return cls(sigma_w, name=name)

    @property
    def is_constant(self) -> bool:
        return self.constant is not None

    def _checked(self, values: Any, points: np.ndarray) -> np.ndarray:
        try:
            arr = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name}(q) must return real numbers, got {values!r}") from None
        if arr.shape != (points.shape[0],):
            raise ValueError(f"{self.name}(q) returned shape {arr.shape} for {points.shape[0]} points "
                             f"(vectorized={self.vectorized}); expected ({points.shape[0]},)")
        bad = ~np.isfinite(arr) | (arr < 0.0)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ValueError(f"{self.name}(q) must be finite and >= 0, got {float(arr[k])!r} "
                             f"at q = {points[k].tolist()}")
        return arr

    def __call__(self, q: Any) -> np.ndarray:
        """sigma_w at the points ``q`` (..., n) [m] -> shape (...)."""
        pts = np.asarray(q, dtype=float)
        if pts.ndim == 0:
            raise ValueError(f"{self.name} is evaluated at a point vector (n,) or (..., n), got {q!r}")
        flat = pts.reshape(-1, pts.shape[-1])
        if self._fn is None:
            return np.full(pts.shape[:-1], self.constant)
        if self.vectorized:
            out = self._checked(self._fn(flat), flat)
        else:
            out = self._checked([self._scalar(self._fn(p)) for p in flat], flat)
        return out.reshape(pts.shape[:-1])

    def _scalar(self, value: Any) -> Any:
        arr = np.asarray(value)
        if arr.size != 1:
            raise ValueError(f"{self.name}(q) must return a scalar for one point, got {value!r}")
        return arr.reshape(())

    def gradient(self, q: Any) -> np.ndarray:
        """d sigma_w / dq [m^(-1/2)] at ``q`` (..., n): the user's derivative, or central differences."""
        pts = np.asarray(q, dtype=float)
        if self._fn is None:
            return np.zeros(pts.shape)
        flat = pts.reshape(-1, pts.shape[-1])
        if self._derivative is not None:
            if self.vectorized:
                grad = np.asarray(self._derivative(flat), dtype=float)
            else:
                grad = np.array([np.asarray(self._derivative(p), dtype=float).reshape(-1) for p in flat])
            if grad.shape != flat.shape or not np.all(np.isfinite(grad)):
                raise ValueError(f"derivative of {self.name} returned shape {grad.shape} "
                                 f"(expected {flat.shape}) or non-finite values")
            return grad.reshape(pts.shape)
        grad = np.empty_like(flat)
        for i in range(flat.shape[1]):
            h = self.fd_step * np.maximum(1.0, np.abs(flat[:, i]))
            up, down = flat.copy(), flat.copy()
            up[:, i] += h
            down[:, i] -= h
            grad[:, i] = (self(up) - self(down)) / (2.0 * h)
        return grad.reshape(pts.shape)

    def __repr__(self) -> str:
        inner = self.constant if self._fn is None else self._fn
        return f"EnvironmentSigma({inner!r}, vectorized={self.vectorized})"


def segment_integral_sigma_w2(start: Any, end: Any, sigma_w: SigmaWLike) -> float:
    """Integral of sigma_w(q)^2 ds [m^2] along the straight segment start -> end (eq. 5, nominal q).

    Constant sigma_w: sigma_w^2 ||end - start|| (closed form); otherwise adaptive Gauss-Kronrod
    quadrature (scipy.integrate.quad) in the arc length.
    """
    sig = EnvironmentSigma.of(sigma_w)
    a = check_array(start, "start", ndim=(1,))
    b = check_array(end, "end", ndim=(1,), last_dim=a.shape[0])
    length = float(np.linalg.norm(b - a))
    if sig.is_constant:
        return float(sig.constant) ** 2 * length
    if length == 0.0:
        return 0.0
    unit = (b - a) / length

    def integrand(s: float) -> float:
        return float(sig(a + s * unit)) ** 2

    value, _err = integrate.quad(integrand, 0.0, length, epsabs=0.0, epsrel=1e-10, limit=200)
    return float(value)


def path_integral_sigma_w2(points: Any, sigma_w: SigmaWLike) -> np.ndarray:
    """Cumulative integral of sigma_w^2 ds [m^2] along the polyline ``points`` (k, n): shape (k,).

    Entry 0 is 0; entry j is the integral over the first j segments (eq. 5 with nominal q).
    """
    sig = EnvironmentSigma.of(sigma_w)
    pts = check_array(points, "points", ndim=(2,))
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    if sig.is_constant:
        parts = float(sig.constant) ** 2 * seg
    else:
        parts = np.array([segment_integral_sigma_w2(pts[j], pts[j + 1], sig) for j in range(len(seg))])
    return np.concatenate([[0.0], np.cumsum(parts)])


class EnvironmentModel:
    """Uncertain fixture position (eq. 5 along the segment from the sensed point to the fixture).

    ``sigma_w0`` [m]: std dev of the offset at the sensed point; ``sigma_w`` [m^(1/2)]: constant
    or a function of position (see :class:`EnvironmentSigma`; pass one for vectorized calls or
    a derivative); ``sensed_point`` [m]: where the environment was last sensed, required unless
    sigma_w is the constant 0.  The offset real - nominal is N(0, var I) per axis, var =
    sigma_w0^2 + integral_{sensed -> nominal} sigma_w(q)^2 ds.
    """

    def __init__(self, sigma_w0: float, sigma_w: SigmaWLike = 0.0,
                 sensed_point: np.ndarray | None = None) -> None:
        self.sigma_w0 = check_sigma(sigma_w0, "sigma_w0")
        self.sigma_w = EnvironmentSigma.of(sigma_w)
        self.sensed_point = None if sensed_point is None else check_array(sensed_point, "sensed_point", ndim=(1,))
        if self.sensed_point is None and not (self.sigma_w.is_constant and self.sigma_w.constant == 0.0):
            raise ValueError(f"sensed_point is required when sigma_w is given (sigma_w = {sigma_w!r}, "
                             "sensed_point = None)")

    def offset_variance(self, nominal: np.ndarray) -> float | np.ndarray:
        """Per-axis variance [m^2] of real - nominal for a nominal point (n,) -> float, or (m, n) -> (m,)."""
        pts = check_array(nominal, "nominal", ndim=(1, 2))
        if self.sensed_point is not None and pts.shape[-1] != self.sensed_point.shape[0]:
            raise ValueError(f"nominal has {pts.shape[-1]} axes, sensed_point has {self.sensed_point.shape[0]}")
        flat = pts.reshape(-1, pts.shape[-1])
        if self.sensed_point is None:
            out = np.full(flat.shape[0], self.sigma_w0**2)
        else:
            # Batches often repeat one nominal point (many trials of one fixture): integrate once each.
            unique, inverse = np.unique(flat, axis=0, return_inverse=True)
            values = np.array([self.sigma_w0**2 + segment_integral_sigma_w2(self.sensed_point, p, self.sigma_w)
                               for p in unique])
            out = values[np.asarray(inverse).reshape(-1)]
        return float(out[0]) if pts.ndim == 1 else out

    def sample_offset(self, nominal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One offset real - nominal [m], same shape as ``nominal`` ((n,) or (m, n))."""
        check_rng(rng)
        pts = check_array(nominal, "nominal", ndim=(1, 2))
        std = np.sqrt(np.asarray(self.offset_variance(pts), dtype=float))
        return rng.standard_normal(pts.shape) * (std[..., None] if pts.ndim == 2 else std)

    def __repr__(self) -> str:
        return (f"EnvironmentModel(sigma_w0={self.sigma_w0!r}, sigma_w={self.sigma_w!r}, "
                f"sensed_point={None if self.sensed_point is None else self.sensed_point.tolist()!r})")
