"""Sensor uncertainty: the paper's Gaussian sensor model (section "Sensor Uncertainty").

Convention (docs/ARCHITECTURE.md, "Units and the sigma convention"):

* ``sigma_c`` is a **standard deviation** [m] (or [rad] for joint coordinates), per axis:
  measured = true + N(0, diag(sigma_c^2)).  A full covariance matrix ``Sigma`` [m^2] is
  supported through :meth:`SensorModel.from_covariance`.
* ``quantization`` [m] is the step of a grid the reading is rounded to after the Gaussian
  noise (the paper's mouse pad: 0.007 in = 1.778e-4 m).  Its error is modelled as uniform on
  [-step/2, step/2], variance step^2/12 (Sheppard); that is accurate when sigma_c is not much
  smaller than the step (for sigma_c << step the rounding error is a deterministic function of
  the true value, not a random variable).
* The paper's eq. 4 writes ``sigma^c`` for a **variance** ("additional Gaussian noise with
  variance sigma^c"); :func:`paper_variance_to_sigma_c` converts such a number to our
  standard deviation.

"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .checks import check_array, check_points, check_positive_int, check_rng, check_sigma, check_sigma_vector

__all__ = [
    "SensorModel",
    "classical_ball_density",
    "paper_variance_to_sigma_c",
    "sensor_density",
    "sigma_c_to_paper_variance",
]


def _check_covariance(value: Any, name: str) -> np.ndarray:
    cov = check_array(value, name, ndim=(2,))
    if cov.shape[0] != cov.shape[1] or cov.shape[0] == 0:
        raise ValueError(f"{name} must be a square matrix, got shape {cov.shape}")
    if not np.allclose(cov, cov.T, rtol=1e-10, atol=1e-300):
        raise ValueError(f"{name} must be symmetric, got {value!r}")
    eig = np.linalg.eigvalsh(cov)
    if eig[0] < -1e-12 * max(eig[-1], 0.0):
        raise ValueError(f"{name} must be positive semi-definite (eigenvalues {eig}), got {value!r}")
    return 0.5 * (cov + cov.T)


# --------------------------------------------------------------------------- conversions


def paper_variance_to_sigma_c(paper_sigma_c: float) -> float:
    """The paper's eq. 4 ``sigma^c`` (a variance [m^2]) -> our ``sigma_c`` (a std dev [m])."""
    return math.sqrt(check_sigma(paper_sigma_c, "paper_sigma_c"))


def sigma_c_to_paper_variance(sigma_c: float) -> float:
    """Our ``sigma_c`` (std dev [m]) -> the number the paper's eq. 4 calls ``sigma^c`` [m^2]."""
    return check_sigma(sigma_c, "sigma_c") ** 2


# --------------------------------------------------------------------------- densities


def sensor_density(q: Any, q_c: Any, Sigma: Any) -> np.ndarray:
    """Density of the paper's Gaussian sensor model (unnumbered equation of "Sensor Uncertainty").

    psi(q) = (2 pi)^(-n/2) det(Sigma)^(-1/2) exp(-(q - q_c)^T Sigma^-1 (q - q_c) / 2)

    (the paper prints the normaliser as ``(2 pi)^n / 2``, a typesetting slip for (2 pi)^(n/2)).
    ``q``: points, shape (..., n) [m]; ``q_c``: the centre, shape (n,) [m]; ``Sigma``: the
    covariance, shape (n, n) [m^2], positive definite.  Returns shape (...) [m^-n].
    """
    cov = _check_covariance(Sigma, "Sigma")
    n = cov.shape[0]
    centre = check_array(q_c, "q_c", ndim=(1,), last_dim=n)
    pts = check_array(q, "q", last_dim=n)
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise ValueError(f"Sigma must be positive definite for a density, got {Sigma!r}") from None
    diff = (pts - centre).reshape(-1, n)
    z = np.linalg.solve(chol, diff.T)  # L z = diff: z^T z is the Mahalanobis distance squared
    maha = np.sum(z * z, axis=0)
    log_norm = 0.5 * n * math.log(2.0 * math.pi) + float(np.sum(np.log(np.diag(chol))))
    return np.exp(-0.5 * maha - log_norm).reshape(pts.shape[:-1])


def classical_ball_density(q: Any, q_c: Any, radius: float) -> np.ndarray:
    """The classical sensor model of the paper's overview: uniform on the ball S(q_c, radius).

    psi(q) = 1 / volume(S) for ||q - q_c|| <= radius, else 0.  ``q`` (..., n), ``q_c`` (n,) [m],
    ``radius`` [m] > 0.  Kept for comparison with the Gaussian model.
    """
    r = check_sigma(radius, "radius")
    if r == 0.0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    centre = check_array(q_c, "q_c", ndim=(1,))
    n = centre.shape[0]
    pts = check_array(q, "q", last_dim=n)
    volume = math.pi ** (n / 2) / math.gamma(n / 2 + 1) * r**n
    inside = np.linalg.norm(pts - centre, axis=-1) <= r
    return np.where(inside, 1.0 / volume, 0.0)


# --------------------------------------------------------------------------- the model


class SensorModel:
    """Measured = true + N(0, Sigma), then rounded to a grid of step ``quantization`` [m].

    ``sigma_c``: std dev [m], a scalar (same on every axis) or one per axis; Sigma =
    diag(sigma_c^2).  Use :meth:`from_covariance` for a full covariance matrix.
    """

    def __init__(self, sigma_c: float | Sequence[float], quantization: float = 0.0) -> None:
        self.sigma_c: np.ndarray = check_sigma_vector(sigma_c, "sigma_c")
        self.quantization: float = check_sigma(quantization, "quantization")
        self._cov: np.ndarray | None = None
        self._factor: np.ndarray | None = None

    @classmethod
    def from_covariance(cls, Sigma: Any, quantization: float = 0.0) -> SensorModel:
        """A sensor with a full covariance matrix ``Sigma`` [m^2] (symmetric, positive semi-definite)."""
        cov = _check_covariance(Sigma, "Sigma")
        model = cls(np.sqrt(np.diag(cov)), quantization)
        model._cov = cov
        # eigh rather than Cholesky: a semi-definite (e.g. planar) sensor is allowed.
        w, v = np.linalg.eigh(cov)
        model._factor = v * np.sqrt(np.clip(w, 0.0, None))
        return model

    @property
    def dim(self) -> int | None:
        """Number of axes fixed by the parameters, or None for a scalar ``sigma_c``."""
        return None if self.sigma_c.ndim == 0 else int(self.sigma_c.shape[0])

    def _check_dim(self, dim: int, name: str) -> None:
        if self.dim is not None and dim != self.dim:
            raise ValueError(f"{name} = {dim} does not match the sensor's {self.dim} axes")

    def gaussian_covariance(self, dim: int) -> np.ndarray:
        """Sigma [m^2] of the Gaussian part alone, shape (dim, dim)."""
        self._check_dim(check_positive_int(dim, "dim"), "dim")
        if self._cov is not None:
            return self._cov.copy()
        return np.diag(np.broadcast_to(self.sigma_c**2, (int(dim),)).astype(float))

    def covariance(self, dim: int) -> np.ndarray:
        """Covariance [m^2] of measured - true: Sigma + (step^2 / 12) I (uniform rounding error)."""
        cov = self.gaussian_covariance(dim)
        return cov + np.eye(cov.shape[0]) * self.quantization**2 / 12.0

    def sample(self, true: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One reading per point of ``true`` (shape (..., n) [m]): true + N(0, Sigma), rounded."""
        check_rng(rng)
        pts, scalar = check_points(true, "true")
        self._check_dim(pts.shape[-1], "true.shape[-1]")
        if self._factor is not None:
            noise = rng.standard_normal(pts.shape) @ self._factor.T
        else:
            noise = rng.standard_normal(pts.shape) * self.sigma_c
        out = pts + noise
        if self.quantization > 0.0:
            out = self.quantization * np.round(out / self.quantization)
        return out.reshape(()) if scalar else out

    def density(self, measured: Any, true: Any) -> np.ndarray:
        """Gaussian density (paper's sensor equation) of ``measured`` given ``true``, no rounding."""
        centre = check_array(true, "true", ndim=(1,))
        return sensor_density(measured, centre, self.gaussian_covariance(centre.shape[0]))

    def __repr__(self) -> str:
        return f"SensorModel(sigma_c={self.sigma_c.tolist()!r}, quantization={self.quantization!r})"
