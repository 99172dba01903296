"""Figures of the control-uncertainty experiment (Figs. 2-5), in the paper's units (inches).

* :func:`plot_paths` (Fig. 2): observed paths (black) and the ideal commanded lines (grey) of one
  star of runs, relative to their start, with circles every inch;
* :func:`plot_histogram` (Fig. 3): the displacements at the last circle (5 in) in 0.005-in buckets,
  with the fitted normal (eq. 4 at the ML estimate) and the best uniform density (zero mean, the
  same variance: half-width sqrt(3) sd) overlaid, both scaled to counts;
* :func:`plot_variances` (Fig. 4): sample variance per distance [in^2] against distance [in] with
  the fitted lines of eq. 4 (plain LS, weighted LS, ML);
* :func:`plot_confidence` (Fig. 5): the chi-square confidence level per distance with the
  rejection threshold.

:func:`control_figures` writes all four PNGs.  Agg backend; nothing is shown.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from puma_uncertainty.estimation.crossings import INCH, CrossingData, lateral_axis  # noqa: E402
from puma_uncertainty.estimation.estimator import Estimate  # noqa: E402
from puma_uncertainty.estimation.runs import Run  # noqa: E402

BUCKET = 0.005  # in, the paper's histogram bucket


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_paths(runs: Sequence[Run], path: str | Path, spacing: float = INCH, n_circles: int = 5,
               normal: Sequence[float] = (0.0, 0.0, 1.0), exaggerate: float = 1.0) -> Path:
    """Fig. 2 for ``runs`` (typically the 16 lines of one place and repetition).

    Paths are drawn in the plane's coordinates (x along the base frame's x projected, inches);
    ``exaggerate`` scales the lateral deviations so that sub-millimetre errors are visible.
    """
    if not runs:
        raise ValueError("plot_paths: no runs to draw")
    n = np.asarray(normal, dtype=float)
    n /= np.linalg.norm(n)
    e1 = np.cross(n, [0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    e1 = -e1 / np.linalg.norm(e1) if e1[0] < 0 else e1 / np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    fig, ax = plt.subplots(figsize=(6, 6))
    theta = np.linspace(0, 2 * math.pi, 361)
    for k in range(1, n_circles + 1):
        r = k * spacing / INCH
        ax.plot(r * np.cos(theta), r * np.sin(theta), color="0.8", lw=0.6)
    for run in runs:
        rel = run.positions - run.origin
        w = lateral_axis(run.direction, n)
        along = rel @ (run.direction - (run.direction @ n) * n)
        lateral = rel @ w
        u = run.direction - (run.direction @ n) * n
        u /= np.linalg.norm(u)
        points = np.outer(along, u) + exaggerate * np.outer(lateral, w)
        ideal = np.outer([0.0, run.length], u)
        ax.plot(ideal @ e1 / INCH, ideal @ e2 / INCH, color="0.6", lw=1.5)
        ax.plot(points @ e1 / INCH, points @ e2 / INCH, color="k", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [in]")
    ax.set_ylabel("y [in]")
    note = f" (lateral deviations x{exaggerate:g})" if exaggerate != 1.0 else ""
    n_directions = len(distinct_directions(runs))
    ax.set_title(f"Motions in {n_directions} direction{'s' if n_directions != 1 else ''}; "
                 f"circles every {spacing / INCH:g} in{note}")
    return _save(fig, path)


def distinct_directions(runs: Sequence[Run], tolerance: float = 1e-3) -> list[np.ndarray]:
    """The different commanded directions among ``runs`` (unit vectors within ``tolerance`` are one)."""
    found: list[np.ndarray] = []
    for run in runs:
        u = np.asarray(run.direction, dtype=float)
        if not any(float(np.linalg.norm(u - f)) < tolerance for f in found):
            found.append(u)
    return found


def first_star(runs: Sequence[Run], tolerance: float = 1e-3) -> list[Run]:
    """The leading runs up to the first repeated direction: one star (one place, one repetition)."""
    star: list[Run] = []
    for run in runs:
        if any(float(np.linalg.norm(np.asarray(run.direction) - np.asarray(r.direction))) < tolerance for r in star):
            break
        star.append(run)
    return star


def plot_histogram(data: CrossingData, estimate: Estimate, path: str | Path, circle: int = -1) -> Path:
    """Fig. 3: displacements at circle ``circle`` (default the last) with the normal and uniform fits."""
    j = circle % data.radii.size
    y = data.displacement[np.isfinite(data.displacement[:, j]), j] / INCH
    if y.size == 0:
        raise ValueError(f"plot_histogram: no displacement at radius {data.radii[j]:.4g} m")
    d = next((x for x in estimate.distances if abs(x.radius - data.radii[j]) < 1e-9), None)
    var = (d.predicted_variance if d else float(np.var(y * INCH))) / INCH ** 2
    sd = math.sqrt(var)
    half = max(np.max(np.abs(y)), 4 * sd)
    edges = np.arange(-math.ceil(half / BUCKET), math.ceil(half / BUCKET) + 1) * BUCKET
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.hist(y, bins=edges, color="0.7", edgecolor="k", lw=0.4, label=f"{y.size} displacements")
    x = np.linspace(edges[0], edges[-1], 400)
    scale = y.size * BUCKET
    ax.plot(x, scale * np.exp(-0.5 * x ** 2 / var) / math.sqrt(2 * math.pi * var), "k-",
            label=f"normal, sd {sd:.4f} in (eq. 4, ML)")
    a = math.sqrt(3.0) * float(np.std(y))
    ax.plot(x, np.where(np.abs(x) <= a, scale / (2 * a), 0.0), "k--", label=f"uniform, half-width {a:.4f} in")
    ax.set_xlabel("displacement [in]")
    ax.set_ylabel(f"points per {BUCKET:g} in bucket")
    ax.set_title(f"Displacements at {data.radii[j] / INCH:g} in, all directions and runs")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_variances(estimate: Estimate, path: str | Path) -> Path:
    """Fig. 4: variance per distance [in^2] with the fitted eq. 4 lines."""
    r = np.array([d.radius for d in estimate.distances])
    s = np.array([d.mean_path_length for d in estimate.distances])
    v = np.array([d.variance for d in estimate.distances])
    n = np.array([d.count for d in estimate.distances])
    fig, ax = plt.subplots(figsize=(6, 4))
    # error bars: the sample variance's sd under normality, sqrt(2 / (n - 1)) var
    ax.errorbar(r / INCH, v / INCH ** 2, yerr=np.sqrt(2.0 / (n - 1)) * v / INCH ** 2, fmt="ko", ms=4,
                capsize=2, label="measured variance")
    grid = np.linspace(0.0, float(s.max()) * 1.05, 100)
    factor = float(np.mean([d.predicted_variance - estimate.ml.sigma_m ** 2 * d.mean_path_length
                            for d in estimate.distances])) / max(estimate.ml.sigma_c ** 2, 1e-300) \
        if estimate.ml.sigma_c > 0 else 1.0
    for fit, style in ((estimate.ols, "k--"), (estimate.wls, "k:"), (estimate.ml, "k-")):
        ax.plot(grid / INCH, fit.predicted_variance(grid, factor) / INCH ** 2, style,
                label=f"{fit.method.upper()}: sigma_c {fit.sigma_c / INCH:.4f} in, "
                      f"sigma_m {fit.sigma_m / math.sqrt(INCH):.4f} in^1/2")
    ax.set_xlabel("distance travelled [in]")
    ax.set_ylabel("variance [in^2]")
    ax.set_xlim(0, None)
    ax.set_ylim(0, None)
    ax.legend(fontsize=7)
    ax.set_title("Variances of the displacements and eq. 4")
    return _save(fig, path)


def plot_chi_square_variances(rows: Sequence[Mapping[str, float | None]], path: str | Path) -> Path:
    """The suite's variance figure [m^2 against m]: each distance's measured variance and eq. 4 at
    the ML fit, from the report's ``chi_square`` rows (``length_m``, ``variance``, ``predicted_variance``)."""
    rows = [r for r in rows if r.get("length_m") is not None]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    s = [r["length_m"] for r in rows]
    ax.plot(s, [r.get("variance") for r in rows], "o", label="measured variance")
    ax.plot(s, [r.get("predicted_variance") for r in rows], "-", label="eq. 4 (ML fit)")
    ax.set_xlabel("distance travelled [m]")
    ax.set_ylabel("variance [m$^2$]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_confidence(estimate: Estimate, path: str | Path) -> Path:
    """Fig. 5: chi-square confidence level per distance; above the threshold the model is rejected."""
    tested = [d for d in estimate.distances if d.confidence_level is not None]
    if not tested:
        raise ValueError("plot_confidence: no distance was tested")
    fig, ax = plt.subplots(figsize=(6, 4))
    r = np.array([d.radius for d in tested]) / INCH
    c = np.array([d.confidence_level for d in tested])
    ax.bar(r, c, width=0.3 * (r[1] - r[0] if r.size > 1 else 1.0), color=["0.7" if x <= estimate.confidence
                                                                          else "k" for x in c])
    ax.axhline(estimate.confidence, color="k", ls="--", lw=0.8, label=f"confidence {estimate.confidence:g}")
    ax.set_ylim(0, 1)
    ax.set_xlabel("distance travelled [in]")
    ax.set_ylabel("confidence level (chi-square)")
    ax.set_title(f"Normal, zero mean, eq. 4: accepted at {estimate.n_distances_accepted}/"
                 f"{estimate.n_distances_tested} distances")
    ax.legend(fontsize=8)
    return _save(fig, path)


def control_figures(runs: Sequence[Run], data: CrossingData, estimate: Estimate, directory: str | Path,
                    star: int | None = None, exaggerate: float = 20.0) -> dict[str, Path]:
    """All four figures into ``directory``; Fig. 2 draws the first ``star`` runs (None: the first
    star, the runs up to the first repeated direction)."""
    directory = Path(directory)
    drawn = first_star(runs) if star is None else list(runs)[:star]
    return {"fig2_paths": plot_paths(drawn, directory / "fig2_paths.png", exaggerate=exaggerate),
            "fig3_histogram": plot_histogram(data, estimate, directory / "fig3_histogram.png"),
            "fig4_variances": plot_variances(estimate, directory / "fig4_variances.png"),
            "fig5_confidence": plot_confidence(estimate, directory / "fig5_confidence.png")}
