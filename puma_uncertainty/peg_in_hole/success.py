"""The per-step success probability Psi(phi) of eq. 8 and its two estimators.

Definitions (state both; they are different numbers):

* **Step criterion** (the paper's eq. 8): for a move from the nominal position ``q`` with
  position std ``sigma_t`` in direction ``phi``,
  ``Psi(phi) = P{p_i in C_f and p_j in CB_S(p_i)}`` with ``p_i ~ N(q, sigma_t^2 I)`` (eq. 6)
  and, independently as in the paper's double integral, ``p_j ~ N(q + v dt d(phi),
  (sigma_t^2 + sigma_m^2 v dt) I)`` (eq. 7).  ``CB_S(p_i)``: obstacle points ``p_j`` such that
  aiming from ``p_i`` at ``p_j`` gives a first impact that sticks on the goal or slides into it
  (:func:`compliance.classify`).  An end point in free space (no impact) counts as no success.
* **Plan success**: the probability that a whole plan ends stuck on the goal edge; predicted by
  Monte Carlo over the model (:func:`puma_uncertainty.peg_in_hole.optimiser.predict_plan_success`).

Estimators of Psi:

* :class:`PaperEstimator` (eq. 13, the reference): N points uniform over the box C, the double
  sum over (free point, obstacle point) pairs weighted by the two densities, O(N^2) segment
  classifications.  The classification does not depend on phi, so a whole direction decision
  reuses it and Psi(phi) is an analytic, differentiable function of phi (only the eq. 7 weights
  move).  Standard error: the exact variance formula of this U-statistic, its moments from an auxiliary sample
  of the densities (:class:`PairMoments`).
* :class:`SamplingEstimator` (better): sample the densities themselves, ``p_i = q + sigma_t z1``,
  ``p_j = q + v dt d(phi) + s z2`` with fixed standard-normal draws (common random numbers over
  phi, so Psi(phi) moves smoothly, in steps of 1/N, and finite differences are meaningful); an
  unbiased Bernoulli mean with standard error ``sqrt(Psi (1 - Psi) / N)`` (Psi (1 - Psi) floored at
  1/N: :func:`trials.binomial_se`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import i0e

from puma_uncertainty.peg_in_hole import compliance as cp
from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.trials import PegModel, binomial_se, open_loop_trials


def _directions(phi: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(phi), np.sin(phi)], axis=-1)


def _check_q(q: np.ndarray, sigma_t: float) -> tuple[np.ndarray, float]:
    q = np.asarray(q, dtype=float).reshape(2)
    if not np.all(np.isfinite(q)):
        raise ValueError(f"q={q.tolist()}: must be finite")
    sigma_t = float(sigma_t)
    if not math.isfinite(sigma_t) or sigma_t <= 0:
        raise ValueError(f"sigma_t={sigma_t!r}: must be finite and > 0")
    return q, sigma_t


@dataclass
class SamplingEstimator:
    """Psi(phi) by sampling eq. 6–7 with common random numbers (see the module docstring)."""

    scene: Scene
    model: PegModel
    q: np.ndarray
    sigma_t: float
    n: int = 10_000
    seed: int | np.random.Generator = 0
    fd_step: float = 0.05

    def __post_init__(self) -> None:
        self.q, self.sigma_t = _check_q(self.q, self.sigma_t)
        if int(self.n) < 2:
            raise ValueError(f"n_samples={self.n!r}: must be >= 2")
        rng = np.random.default_rng(self.seed)
        z1 = rng.standard_normal((self.n, 2))
        self.z2 = rng.standard_normal((self.n, 2))
        self.p_i = self.q + self.sigma_t * z1
        self.free_i = ~self.scene.inside(self.p_i)
        self.s_end = math.sqrt(self.sigma_t ** 2 + self.model.move_variance)
        self._base = self.q + self.s_end * self.z2  # p_j minus the phi-dependent mean shift
        self._fi = np.nonzero(self.free_i)[0]

    def successes(self, phi: np.ndarray) -> np.ndarray:
        """(K, N) bool: sample n is a success for direction phi[k]."""
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        out = np.zeros((len(phi), self.n), dtype=bool)
        fi = self._fi
        if len(fi) == 0:
            return out
        p_i = self.p_i[fi]
        ends = self._base[fi][None] + self.model.step * _directions(phi)[:, None, :]  # (K, F, 2)
        ends = ends.reshape(-1, 2)
        starts = np.broadcast_to(p_i[None], (len(phi), len(fi), 2)).reshape(-1, 2)
        inside = self.scene.inside(ends)
        sel = np.nonzero(inside)[0]
        ok = np.zeros(len(ends), dtype=bool)
        if len(sel):
            ok[sel] = cp.is_success(cp.classify(self.scene, self.model.mu, starts[sel], ends[sel]))
        out[:, fi] = ok.reshape(len(phi), len(fi))
        return out

    def evaluate(self, phi: np.ndarray, chunk: int = 400_000) -> tuple[np.ndarray, np.ndarray]:
        """(Psi, standard error) at each direction of ``phi``."""
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        per = max(1, chunk // max(1, len(self._fi)))
        psi = np.concatenate([self.successes(phi[k:k + per]).mean(axis=1) for k in range(0, len(phi), per)]) \
            if len(phi) else np.zeros(0)
        return psi, binomial_se(psi, self.n)

    def derivatives(self, phi: float) -> tuple[float, float, float]:
        """(Psi, dPsi/dphi, d2Psi/dphi2) by central differences of the CRN estimate."""
        h = self.fd_step
        f = self.evaluate(np.array([phi - h, phi, phi + h]))[0]
        return float(f[1]), float((f[2] - f[0]) / (2 * h)), float((f[2] - 2 * f[1] + f[0]) / h ** 2)


class PairMoments:
    """The variance of the eq. 13 estimate, from the densities (known) and an auxiliary sample.

    Eq. 13 is ``(1/N^2) sum_{i != j} k(x_i, x_j)``, x uniform over C (area A), ``k(x, y) = A^2
    f(x) S(x, y) g(y)`` (f: eq. 6, g: eq. 7, S: the success indicator, 0 unless x is free and y in
    an obstacle, so ``k(x, y) k(y, x) = 0``).  Its exact variance is

        N^-4 [N(N-1) (E k^2 - 2 Psi^2) + N(N-1)(N-2) (m_row + m_col - 4 Psi^2)]

    with ``E k^2 = A^2 E_fg[f g S]``, ``m_row = A E_f[f r^2]`` (``r(x) = E_g S(x, .)``) and
    ``m_col = A E_g[g c^2]`` (``c(y) = E_f S(., y)``).  These are estimated from ``m`` draws
    x1, x2 ~ f and y1, y2 from the direction-averaged eq. 7 (reweighted per phi by the von Mises
    kernel, as in :class:`RingEstimator`), the squares by two independent inner draws.  At the
    paper's N = 200 about two of the uniform points fall where f is not negligible, so the points
    themselves cannot estimate this variance (their jackknife's z-scores had rms 8).
    """

    def __init__(self, scene: Scene, model: PegModel, q: np.ndarray, sigma_t: float, m: int,
                 rng: np.random.Generator) -> None:
        if int(m) < 2:
            raise ValueError(f"se_samples={m!r}: must be >= 2")
        self.area, self.q, self.step = scene.area, q, model.step
        self.s2 = sigma_t ** 2 + model.move_variance
        x1, x2 = (q + sigma_t * rng.standard_normal((m, 2)) for _ in range(2))
        y1, y2 = (q + self.step * _directions(rng.uniform(-math.pi, math.pi, m)) +
                  math.sqrt(self.s2) * rng.standard_normal((m, 2)) for _ in range(2))
        free1, free2 = ~scene.inside(x1), ~scene.inside(x2)
        obs1, obs2 = scene.inside(y1), scene.inside(y2)

        def success(x, y, ok):
            out = np.zeros(m, dtype=bool)
            idx = np.nonzero(ok)[0]
            if len(idx):
                out[idx] = cp.is_success(cp.classify(scene, model.mu, x[idx], y[idx]))
            return out

        s11 = success(x1, y1, free1 & obs1)
        s12 = success(x1, y2, s11 & obs2)      # only the products with s11 are needed
        s21 = success(x2, y1, s11 & free2)
        self.m = m
        f1 = np.exp(-np.sum((x1 - q) ** 2, axis=1) / (2 * sigma_t ** 2)) / (2 * math.pi * sigma_t ** 2)
        self.i11 = np.nonzero(s11)[0]
        self.f1 = f1[self.i11]
        self.y1 = y1[self.i11]
        self.s12, self.s21 = s12[self.i11], s21[self.i11]

        def kernel(y):     # (alpha, kappa, log normaliser) of the von Mises reweighting
            d = y - q
            kappa = np.sqrt(np.sum(d * d, axis=1)) * self.step / self.s2
            return np.arctan2(d[:, 1], d[:, 0]), kappa, -np.log(i0e(kappa)) - kappa

        self.k1, self.k2 = kernel(self.y1), kernel(y2[self.i11])

    @staticmethod
    def _omega(kern, phi: np.ndarray) -> np.ndarray:
        alpha, kappa, log_norm = kern
        return np.exp(kappa * np.cos(alpha[None] - phi[:, None]) + log_norm)

    def variance(self, phi: np.ndarray, n: int) -> np.ndarray:
        """Variance of the eq. 13 estimate with ``n`` points at each direction ``phi`` (K,)."""
        w1 = self._omega(self.k1, phi)                                   # (K, M11)
        centre = self.q + self.step * _directions(phi)                     # (K, 2)
        g1 = np.exp(-np.sum((self.y1[None] - centre[:, None]) ** 2, axis=-1) / (2 * self.s2)) \
            / (2 * math.pi * self.s2)
        psi = w1.sum(axis=1) / self.m
        ek2 = self.area ** 2 * (self.f1 * g1 * w1).sum(axis=1) / self.m
        m_row = self.area * (self.f1 * w1 * self._omega(self.k2, phi) * self.s12).sum(axis=1) / self.m
        m_col = self.area * (g1 * w1 * self.s21).sum(axis=1) / self.m
        var = n * (n - 1) * (ek2 - 2 * psi ** 2) + n * (n - 1) * (n - 2) * (m_row + m_col - 4 * psi ** 2)
        return np.maximum(var, 0.0) / float(n) ** 4


@dataclass
class PaperEstimator:
    """The paper's eq. 13 estimator: uniform points over C, O(N^2) pairs.

    ``prune`` drops points whose density weight is below 1e-12 of the largest for every
    direction (their terms are negligible); it changes the estimate by < 1e-12 relative, not
    its statistics, and keeps tests fast.  ``prune=False`` is the paper's algorithm as written.
    """

    scene: Scene
    model: PegModel
    q: np.ndarray
    sigma_t: float
    n: int = 200
    seed: int | np.random.Generator = 0
    prune: bool = True
    se_samples: int = 20_000

    def __post_init__(self) -> None:
        self.q, self.sigma_t = _check_q(self.q, self.sigma_t)
        if int(self.n) < 2:
            raise ValueError(f"n_samples={self.n!r}: must be >= 2")
        rng = np.random.default_rng(self.seed)
        xmin, xmax, ymin, ymax = self.scene.bounds
        pts = np.column_stack([rng.uniform(xmin, xmax, self.n), rng.uniform(ymin, ymax, self.n)])
        inside = self.scene.inside(pts)
        self.points = pts
        self.s_end = math.sqrt(self.sigma_t ** 2 + self.model.move_variance)
        free_idx = np.nonzero(~inside)[0]
        obs_idx = np.nonzero(inside)[0]
        d2 = np.sum((pts[free_idx] - self.q) ** 2, axis=1)
        self.w_free = np.exp(-d2 / (2 * self.sigma_t ** 2)) / (2 * math.pi * self.sigma_t ** 2)
        if self.prune:
            # eq. 7 weight is largest on the circle |p - q| = v dt: bound it by the radial distance
            r = np.abs(np.linalg.norm(pts[obs_idx] - self.q, axis=1) - self.model.step)
            keep_o = r ** 2 / (2 * self.s_end ** 2) < 28.0
            keep_f = d2 / (2 * self.sigma_t ** 2) < 28.0
            free_idx, self.w_free = free_idx[keep_f], self.w_free[keep_f]
            obs_idx = obs_idx[keep_o]
        self.free_idx, self.obs_idx = free_idx, obs_idx
        fi = np.repeat(free_idx, len(obs_idx))
        oj = np.tile(obs_idx, len(free_idx))
        ok = np.zeros(len(fi), dtype=bool)
        if len(fi):
            ok = cp.is_success(cp.classify(self.scene, self.model.mu, pts[fi], pts[oj]))
        self.S = ok.reshape(len(free_idx), len(obs_idx)).astype(float)
        self.row = self.S.T @ self.w_free  # (O,): sum over free points of w_i S_ij
        self.scale = (self.scene.area / self.n) ** 2
        self._moments = PairMoments(self.scene, self.model, self.q, self.sigma_t, self.se_samples, rng)

    def _weights(self, phi: np.ndarray, order: int = 0) -> np.ndarray:
        """eq. 7 density (and its phi-derivatives) at the obstacle points, (K, O)."""
        c = self.q + self.model.step * _directions(phi)          # (K, 2)
        c1 = self.model.step * np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
        diff = c[:, None, :] - self.points[self.obs_idx][None]   # (K, O, 2)
        s2 = self.s_end ** 2
        w = np.exp(-np.sum(diff ** 2, axis=-1) / (2 * s2)) / (2 * math.pi * s2)
        if order == 0:
            return w
        g = np.sum(diff * c1[:, None, :], axis=-1) / s2         # d/dphi of the exponent is -g
        if order == 1:
            return -g * w
        cc = np.sum(diff * (-(c - self.q))[:, None, :], axis=-1)  # diff . c''
        return w * (g ** 2 - (self.model.step ** 2 + cc) / s2)

    def evaluate(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Psi, standard error: :class:`PairMoments`) at each direction."""
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        w = self._weights(phi)                                  # (K, O)
        total = w @ self.row                                    # (K,)
        psi = self.scale * total
        return psi, np.sqrt(self._moments.variance(phi, self.n))

    def derivatives(self, phi: float) -> tuple[float, float, float]:
        """(Psi, dPsi/dphi, d2Psi/dphi2), analytic in phi (the pairs do not move)."""
        p = np.array([phi], dtype=float)
        return tuple(float(self.scale * (self._weights(p, k) @ self.row)[0]) for k in range(3))  # type: ignore[return-value]


@dataclass
class RingEstimator:
    """Psi(phi) by sampling eq. 6 and eq. 7 mixed over all directions, reweighted per phi.

    ``p_i = q + sigma_t z1`` (eq. 6); ``p_j = q + v dt d(theta) + s z2`` with theta uniform: the
    eq. 7 density averaged over directions, ``g(p) = psi7_avg``, which is analytic for an
    isotropic Gaussian.  Each pair is classified once, for all phi; its weight
    ``psi7(p_j; phi) / g(p_j) = exp(kappa cos(alpha - phi)) / I0(kappa)`` (alpha the angle of
    ``p_j - q``, ``kappa = |p_j - q| v dt / s^2``) is a von Mises kernel in phi, so Psi(phi) is an
    exactly smooth function of phi with analytic derivatives (common random numbers by
    construction), and a whole direction decision costs N classifications.
    """

    scene: Scene
    model: PegModel
    q: np.ndarray
    sigma_t: float
    n: int = 10_000
    seed: int | np.random.Generator = 0

    def __post_init__(self) -> None:
        self.q, self.sigma_t = _check_q(self.q, self.sigma_t)
        if int(self.n) < 2:
            raise ValueError(f"n_samples={self.n!r}: must be >= 2")
        rng = np.random.default_rng(self.seed)
        z1 = rng.standard_normal((self.n, 2))
        z2 = rng.standard_normal((self.n, 2))
        theta = rng.uniform(-math.pi, math.pi, self.n)
        self.s_end = math.sqrt(self.sigma_t ** 2 + self.model.move_variance)
        big_r = self.model.step
        # p_i = q + sigma_t z1 and p_j = q + v dt d(theta) + s z2, formed a coordinate at a time:
        # numpy broadcasts q (2,) against (N, 2) with an inner loop of length 2, ten times slower
        # (the same operations in the same order, so the same numbers).  A pair can only
        # succeed with p_i free and p_j in an obstacle, so p_j (and its cos, sin) is only
        # formed, and tested, for the free p_i
        p_i = np.empty((self.n, 2))
        for k in range(2):
            p_i[:, k] = self.q[k] + self.sigma_t * z1[:, k]
        free = np.nonzero(~self.scene.inside(p_i))[0]
        th = theta[free]
        p_j = np.empty((len(free), 2))
        for k, trig in enumerate((np.cos, np.sin)):
            p_j[:, k] = self.q[k] + big_r * trig(th) + self.s_end * z2[free, k]
        hit = np.nonzero(self.scene.inside(p_j))[0]
        cand = free[hit]
        ok = np.zeros(len(cand), dtype=bool)
        if len(cand):
            ok = cp.is_success(cp.classify(self.scene, self.model.mu, p_i[cand], p_j[hit]))
        good = hit[ok]
        dx, dy = p_j[good, 0] - self.q[0], p_j[good, 1] - self.q[1]
        self.alpha = np.arctan2(dy, dx)
        self.kappa = np.sqrt(dx * dx + dy * dy) * big_r / self.s_end ** 2   # = np.linalg.norm(d, axis=1)
        self._log_norm = -np.log(i0e(self.kappa))  # weight = exp(kappa (cos - 1) + log_norm)
        self._peak_weight = 1.0 / float(i0e(big_r ** 2 / self.s_end ** 2))   # at |p_j - q| = v dt, alpha = phi
        # kappa cos(alpha - phi) = [cos phi, sin phi] . kappa [cos alpha, sin alpha]: the log
        # weights of K directions are one (K, 3) @ (3, M) product, rows (kc, ks, log_norm - kappa)
        self._coef = np.ascontiguousarray(np.stack([self.kappa * np.cos(self.alpha),
                                                    self.kappa * np.sin(self.alpha),
                                                    self._log_norm - self.kappa]))

    def _weights(self, phi: np.ndarray) -> np.ndarray:
        """The von Mises weights (K, M) of the successful pairs at the directions ``phi`` (K,)."""
        basis = np.empty((len(phi), 3))                    # (K, 3) rows (cos phi, sin phi, 1)
        np.cos(phi, out=basis[:, 0])
        np.sin(phi, out=basis[:, 1])
        basis[:, 2] = 1.0
        return np.exp(basis @ self._coef)

    def evaluate(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        w = self._weights(phi)
        psi = w.sum(axis=1) / self.n
        var = np.maximum(np.einsum("km,km->k", w, w) / self.n - psi ** 2, 0.0)
        # floored as if one success at the ring's peak weight had been drawn (the binomial 1/n
        # floor's analogue): with few successes drawn the sample variance misses the weights
        # of those not drawn, and with none it is 0
        return psi, np.sqrt(np.maximum(var, self._peak_weight ** 2 / self.n) / self.n)

    def derivatives(self, phi: float) -> tuple[float, float, float]:
        # d/dphi of kappa cos(alpha - phi) is kappa sin(alpha - phi), and of that -kappa cos(alpha - phi)
        w = self._weights(np.array([phi], dtype=float))[0]
        c, s = math.cos(phi), math.sin(phi)
        kc, ks = self._coef[0], self._coef[1]
        kcos = kc * c + ks * s
        ksin = ks * c - kc * s
        return (float(w.sum() / self.n), float((w * ksin).sum() / self.n),
                float((w * (ksin * ksin - kcos)).sum() / self.n))


@dataclass
class GuardedEstimator:
    """An alternative criterion (not the paper's): P{holding phi from N(q, sigma_t^2 I) until the
    robot sticks ends on the goal}, i.e. eq. 8's question asked about the whole guarded move
    instead of one move of length v dt.  Estimated by simulating the guarded moves
    (:func:`trials.open_loop_trials`) with common random numbers across phi.
    """

    scene: Scene
    model: PegModel
    q: np.ndarray
    sigma_t: float
    n: int = 1000
    seed: int | np.random.Generator = 0
    fd_step: float = 0.05
    hold_moves: int = 12

    def __post_init__(self) -> None:
        self.q, self.sigma_t = _check_q(self.q, self.sigma_t)
        if int(self.n) < 2:
            raise ValueError(f"n_samples={self.n!r}: must be >= 2")
        self._seed = int(np.random.default_rng(self.seed).integers(2 ** 63)) \
            if isinstance(self.seed, np.random.Generator) else int(self.seed)

    def evaluate(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        psi = np.empty(len(phi))
        for k, f in enumerate(phi):
            r = open_loop_trials(self.scene, self.model, self.q, np.array([f]), self.n, self._seed,
                                hold_moves=self.hold_moves, initial_sigma=self.sigma_t)
            psi[k] = r.rate
        return psi, binomial_se(psi, self.n)

    def derivatives(self, phi: float) -> tuple[float, float, float]:
        h = self.fd_step
        f = self.evaluate(np.array([phi - h, phi, phi + h]))[0]
        return float(f[1]), float((f[2] - f[0]) / (2 * h)), float((f[2] - 2 * f[1] + f[0]) / h ** 2)


ESTIMATORS = ("ring", "sampling", "paper", "guarded")


def make_estimator(kind: str, scene: Scene, model: PegModel, q: np.ndarray, sigma_t: float,
                   n: int, seed: int | np.random.Generator = 0):
    """``kind`` 'sampling' (eq. 8, the better estimator), 'paper' (eq. 8 by eq. 13) or
    'guarded' (the whole-guarded-move criterion, :class:`GuardedEstimator`)."""
    if kind == "ring":
        return RingEstimator(scene, model, q, sigma_t, n=n, seed=seed)
    if kind == "guarded":
        return GuardedEstimator(scene, model, q, sigma_t, n=n, seed=seed)
    if kind == "sampling":
        return SamplingEstimator(scene, model, q, sigma_t, n=n, seed=seed)
    if kind == "paper":
        return PaperEstimator(scene, model, q, sigma_t, n=n, seed=seed)
    raise ValueError(f"estimator={kind!r}: expected one of {', '.join(ESTIMATORS)}")
