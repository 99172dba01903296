"""The optimised hot path of a direction decision gives the straightforward computation's numbers.

The reference below is the planner's code as first written (issue 8's baseline): the even-odd
test and the segment cast over (M, E, 2) arrays, dot products by ``np.sum``, the compliant
motion loop as it was, and the ring estimator's weights as ``exp(kappa (cos(alpha - phi) - 1))
/ i0e(kappa)``.  The optimised primitives must agree exactly (same operations in the same
order: booleans, outcomes, tau and edges bit for bit); Psi, its standard error and its
derivatives to ~1e-12 relative (the weights now come from one matrix product: rounding only).
"""
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.special import i0, i0e

from puma_uncertainty.peg_in_hole import compliance as cp
from puma_uncertainty.peg_in_hole import geometry as geo
from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.success import PaperEstimator, RingEstimator, SamplingEstimator
from puma_uncertainty.peg_in_hole.trials import PegModel

M = ps.PAPER_MODEL
TWO = {  # two obstacles, the second given clockwise (reoriented), goal on the first
    "name": "two", "bounds": [-3, 3, -2, 3],
    "obstacles": [[[-3, -1], [3, -1], [3, 0], [0.5, 0], [0.5, -0.6], [-0.5, -0.6], [-0.5, 0], [-3, 0]],
                  [[-1.5, 1.0], [-1.5, 1.6], [-0.8, 1.6], [-0.8, 1.0]]],
    "goal": [[-0.5, -0.6], [0.5, -0.6]],
}
# (scene, model, q, sigma_t): the benchmark's belief, the paper's start, a pocket, and a sharp
# von Mises kernel (small noise: kappa in the hundreds)
CASES = [
    ("notch", M, (0.0, 0.6), 0.2),
    ("notch", replace(M, dt=2.0), (-1.2, 1.5), 0.1),
    ("pocket", M, (-1.4, 0.8), 0.2),
    ("pocket", PegModel(sigma_0=0.02, sigma_m=0.05, v=1.0, dt=1.0, mu=0.3), (0.2, 0.4), 0.02),
    ("two", replace(M, mu=0.2), (0.0, 0.5), 0.25),
]


def _scene(name):
    return geo.Scene.from_config(TWO) if name == "two" else ps.scene(name)


# ----------------------------------------------------------------- the reference
def ref_contains(vertices, points):
    p = np.asarray(points, dtype=float)
    a = vertices
    b = np.roll(a, -1, axis=0)
    px, py = p[..., None, 0], p[..., None, 1]
    cond = (a[:, 1] > py) != (b[:, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return (np.count_nonzero(cond & (px < xint), axis=-1) % 2) == 1


def ref_inside(scene, points):
    p = np.asarray(points, dtype=float)
    out = np.zeros(p.shape[:-1], dtype=bool)
    for poly in scene.obstacles:
        out |= ref_contains(poly.vertices, p)
    return out


def ref_cast(scene, origin, delta, exclude=None, exclude2=None):
    cross = geo._cross
    o = np.asarray(origin, dtype=float)[:, None, :]
    d = np.asarray(delta, dtype=float)[:, None, :]
    a = scene.edge_a[None]
    e = (scene.edge_b - scene.edge_a)[None]
    denom = cross(d, e)
    ao = a - o
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = cross(ao, e) / denom
        s = cross(ao, d) / denom
    eps = 1e-12
    valid = (np.abs(denom) > 1e-300) & (tau > eps) & (tau <= 1.0 + eps) & (s >= -eps) & (s <= 1.0 + eps)
    cols = np.arange(scene.n_edges)[None]
    if exclude is not None:
        valid &= cols != np.asarray(exclude)[:, None]
    if exclude2 is not None:
        valid &= cols != np.asarray(exclude2)[:, None]
    tau = np.where(valid, tau, np.inf)
    edge = np.argmin(tau, axis=1)
    best = tau[np.arange(len(edge)), edge]
    edge = np.where(np.isfinite(best), edge, -1)
    return best, edge


def ref_resolve_vertex(scene, e1, u, mu):
    e2 = scene.next_edge[e1]
    n1, n2 = scene.edge_n[e1], scene.edge_n[e2]
    t1, t2 = scene.edge_t[e1], scene.edge_t[e2]
    un1 = np.sum(u * n1, axis=1)
    un2 = np.sum(u * n2, axis=1)
    convex = scene.convex_end[e1]
    free = np.where(convex, (un1 >= 0) | (un2 >= 0), (un1 >= 0) & (un2 >= 0))
    ua1 = -np.sum(u * t1, axis=1)
    ua2 = np.sum(u * t2, axis=1)
    c1 = (un1 < 0) & (ua1 > 0)
    c2 = (un2 < 0) & (ua2 > 0)
    pick2 = c2 & (~c1 | (ua2 >= ua1))
    pick1 = c1 & ~pick2
    edge = np.where(pick2, e2, e1)
    sgn = np.where(pick2, 1.0, -1.0)
    ut = np.sum(u * scene.edge_t[edge], axis=-1)
    un = np.sum(u * scene.edge_n[edge], axis=-1)
    slides = np.abs(ut) > mu * np.abs(un)
    action = np.where(free, cp.LEAVE, np.where((pick1 | pick2) & slides, cp.SLIDE_ON, cp.STICK))
    return action, edge, sgn


def ref_advance(scene, mu, state, u, speed, t_left, max_events=64):
    u = np.asarray(u, dtype=float)
    speed = np.asarray(speed, dtype=float)
    t = np.array(t_left, dtype=float)
    slide_speed = np.zeros(len(u))
    far = 4.0 * scene.diameter
    for _ in range(max_events):
        if not np.any(state.mode <= cp.ACTIVE_MAX):
            break
        idx = np.nonzero(state.mode == cp.FREE)[0]
        if len(idx):
            p = state.pos[idx]
            ui = u[idx]
            unbounded = ~np.isfinite(t[idx])
            reach = np.where(unbounded, far + np.linalg.norm(p, axis=1), speed[idx] * t[idx])
            delta = ui * reach[:, None]
            tau, e = ref_cast(scene, p, delta, state.ex1[idx], state.ex2[idx])
            hit = np.isfinite(tau)
            state.ex1[idx] = -1
            state.ex2[idx] = -1
            tau_c = np.where(hit, tau, 1.0)
            newpos = p + delta * tau_c[:, None]
            used = np.where(speed[idx] > 0, tau_c * reach / np.maximum(speed[idx], 1e-300), 0.0)
            t[idx] = np.where(unbounded, np.inf, np.maximum(t[idx] - used, 0.0))
            state.pos[idx] = newpos
            state.edge[idx] = np.where(hit, e, -1)
            state.mode[idx] = np.where(hit, cp.EDGE, np.where(unbounded, cp.ESCAPED, cp.TIME_FREE))
        idx = np.nonzero(state.mode == cp.EDGE)[0]
        if len(idx):
            e = state.edge[idx]
            ui = u[idx]
            tn, nn = scene.edge_t[e], scene.edge_n[e]
            ut = np.sum(ui * tn, axis=1)
            un = np.sum(ui * nn, axis=1)
            leave = un >= 0
            slides = ~leave & (np.abs(ut) > mu * np.abs(un))
            decided = ~leave & (state.first[idx] < 0)
            state.first[idx] = np.where(decided, np.where(slides, cp.SLIDE_ON, cp.STICK), state.first[idx])
            state.ex1[idx] = np.where(leave, e, -1)
            state.sgn[idx] = np.where(ut >= 0, 1.0, -1.0)
            slide_speed[idx] = speed[idx] * (np.abs(ut) - mu * np.abs(un))
            state.mode[idx] = np.where(leave, cp.FREE, np.where(slides, cp.SLIDE, cp.STUCK))
        idx = np.nonzero(state.mode == cp.SLIDE)[0]
        if len(idx):
            e = state.edge[idx]
            sg = state.sgn[idx]
            target = np.where((sg > 0)[:, None], scene.edge_b[e], scene.edge_a[e])
            dist = np.linalg.norm(target - state.pos[idx], axis=1)
            vs = slide_speed[idx]
            need = dist / np.maximum(vs, 1e-300)
            reaches = need <= t[idx]
            step = np.where(reaches, dist, vs * t[idx])
            state.pos[idx] = np.where(reaches[:, None], target,
                                      state.pos[idx] + (sg * step)[:, None] * scene.edge_t[e])
            t[idx] = np.where(reaches, t[idx] - need, 0.0)
            state.edge[idx] = np.where(reaches, np.where(sg > 0, e, scene.prev_edge[e]), e)
            state.mode[idx] = np.where(reaches, cp.VERTEX, cp.TIME_CONTACT)
        idx = np.nonzero(state.mode == cp.VERTEX)[0]
        if len(idx):
            e1 = state.edge[idx]
            ui = u[idx]
            action, e, sg = ref_resolve_vertex(scene, e1, ui, mu)
            decided = (action != cp.LEAVE) & (state.first[idx] < 0)
            state.first[idx] = np.where(decided, np.where(action == cp.SLIDE_ON, cp.SLIDE_ON, cp.STICK),
                                        state.first[idx])
            leave = action == cp.LEAVE
            state.ex1[idx] = np.where(leave, e1, -1)
            state.ex2[idx] = np.where(leave, scene.next_edge[e1], -1)
            tn, nn = scene.edge_t[e], scene.edge_n[e]
            slide_speed[idx] = speed[idx] * (np.abs(np.sum(ui * tn, axis=1)) - mu * np.abs(np.sum(ui * nn, axis=1)))
            state.edge[idx] = np.where(action == cp.SLIDE_ON, e, e1)
            state.sgn[idx] = sg
            state.mode[idx] = np.where(leave, cp.FREE, np.where(action == cp.SLIDE_ON, cp.SLIDE, cp.STUCK))
    left = state.mode <= cp.ACTIVE_MAX
    state.mode[left] = np.where(state.edge[left] >= 0, cp.TIME_CONTACT, cp.TIME_FREE)
    return state


def ref_classify(scene, mu, p0, p1):
    p0 = np.asarray(p0, dtype=float)
    d = np.asarray(p1, dtype=float) - p0
    out = np.full(len(p0), cp.NO_CONTACT, dtype=np.int64)
    tau, e = ref_cast(scene, p0, d)
    hit = np.nonzero(np.isfinite(tau))[0]
    if len(hit) == 0:
        return out
    dh = d[hit]
    u = dh / np.linalg.norm(dh, axis=1)[:, None]
    state = cp.MotionState.free(p0[hit] + dh * tau[hit, None])
    state.mode[:] = cp.EDGE
    state.edge[:] = e[hit]
    m = len(hit)
    ref_advance(scene, mu, state, u, np.ones(m), np.full(m, np.inf))
    good = (state.mode == cp.STUCK) & scene.on_goal(state.pos)
    stick_first = state.first == cp.STICK
    out[hit] = np.where(good, np.where(stick_first, cp.STICK_GOAL, cp.SLIDE_TO_GOAL),
                        np.where(stick_first, cp.STICK_ELSEWHERE, cp.SLIDE_AWAY))
    return out


class RefRing:
    """The ring estimator as first written: every sample tested, weights by cos(alpha - phi)."""

    def __init__(self, scene, model, q, sigma_t, n, seed):
        rng = np.random.default_rng(seed)
        z1 = rng.standard_normal((n, 2))
        z2 = rng.standard_normal((n, 2))
        theta = rng.uniform(-math.pi, math.pi, n)
        q = np.asarray(q, dtype=float)
        s_end = math.sqrt(sigma_t ** 2 + model.move_variance)
        p_i = q + sigma_t * z1
        p_j = q + model.step * np.stack([np.cos(theta), np.sin(theta)], axis=-1) + s_end * z2
        cand = np.nonzero(~ref_inside(scene, p_i) & ref_inside(scene, p_j))[0]
        ok = np.zeros(n, dtype=bool)
        ok[cand] = cp.is_success(ref_classify(scene, model.mu, p_i[cand], p_j[cand]))
        d = p_j[ok] - q
        self.n = n
        self.alpha = np.arctan2(d[:, 1], d[:, 0])
        self.kappa = np.linalg.norm(d, axis=1) * model.step / s_end ** 2
        self.log_norm = -np.log(i0e(self.kappa))
        k0 = model.step ** 2 / s_end ** 2       # the weight's peak: |p_j - q| = v dt towards phi
        self.peak = math.exp(k0) / i0(k0)

    def _w(self, phi):
        c = np.cos(self.alpha[None] - phi[:, None])
        return np.exp(self.kappa[None] * (c - 1.0) + self.log_norm[None]), c

    def evaluate(self, phi):
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        w, _ = self._w(phi)
        psi = w.sum(axis=1) / self.n
        var = np.maximum((w * w).sum(axis=1) / self.n - psi ** 2, 0.0)
        return psi, np.sqrt(np.maximum(var, self.peak ** 2 / self.n) / self.n)

    def derivatives(self, phi):
        p = np.array([phi], dtype=float)
        w, c = self._w(p)
        sn = np.sin(self.alpha[None] - p[:, None])
        k = self.kappa[None]
        return (float(w.sum() / self.n), float((w * k * sn).sum() / self.n),
                float((w * (k * k * sn * sn - k * c)).sum() / self.n))


def _route_through_reference(monkeypatch):
    """Make the estimators use the reference primitives (Scene.inside, Scene.cast, classify)."""
    monkeypatch.setattr(geo.Scene, "inside", ref_inside)
    monkeypatch.setattr(geo.Scene, "cast", ref_cast)
    monkeypatch.setattr(cp, "classify", ref_classify)


# ----------------------------------------------------------------- the comparisons
def _segments(scene, m, seed):
    """Random segments over the bounds, plus ones through the vertices and along the edges."""
    rng = np.random.default_rng(seed)
    xmin, xmax, ymin, ymax = scene.bounds
    lo, hi = np.array([xmin, ymin]), np.array([xmax, ymax])
    p0 = lo + (hi - lo) * rng.random((m, 2))
    p1 = lo + (hi - lo) * rng.random((m, 2))
    v = scene.edge_a
    k = rng.integers(len(v), size=m // 4)
    p1[: m // 4] = v[k]                                   # aimed exactly at a vertex
    p0[m // 4: m // 2] = v[k]                             # starting on a vertex ...
    p1[m // 4: m // 2] = v[k] + 2 * scene.edge_t[k]       # ... along an edge
    return p0, p1


@pytest.mark.parametrize("name", ["notch", "pocket", "two"])
def test_inside_and_cast_are_the_reference_bit_for_bit(name):
    sc = _scene(name)
    p0, p1 = _segments(sc, 4000, seed=1)
    pts = np.concatenate([p0, p1, sc.edge_a, 0.5 * (sc.edge_a + sc.edge_b),
                          sc.edge_a + 1e-9 * sc.edge_n, sc.edge_a - 1e-9 * sc.edge_n])
    np.testing.assert_array_equal(sc.inside(pts), ref_inside(sc, pts))
    np.testing.assert_array_equal(sc.inside(pts.reshape(-1, 4, 2)), ref_inside(sc, pts.reshape(-1, 4, 2)))
    assert sc.inside(pts[0]).shape == ()
    rng = np.random.default_rng(2)
    ex1 = rng.integers(-1, sc.n_edges, size=len(p0))
    ex2 = rng.integers(-1, sc.n_edges, size=len(p0))
    for args in ((), (ex1,), (ex1, ex2)):
        tau, edge = sc.cast(p0, p1 - p0, *args)
        tau_r, edge_r = ref_cast(sc, p0, p1 - p0, *args)
        np.testing.assert_array_equal(tau, tau_r)
        np.testing.assert_array_equal(edge, edge_r)
        assert np.any(edge >= 0) and np.any(edge < 0)


@pytest.mark.parametrize("name, mu", [("notch", 0.6), ("pocket", 0.2), ("two", 0.0), ("two", 2.0)])
def test_classify_is_the_reference(name, mu):
    sc = _scene(name)
    p0, p1 = _segments(sc, 4000, seed=3)
    keep = ~sc.inside(p0)
    out = cp.classify(sc, mu, p0[keep], p1[keep])
    np.testing.assert_array_equal(out, ref_classify(sc, mu, p0[keep], p1[keep]))
    assert len(np.unique(out)) >= 4


@pytest.mark.parametrize("name, model, q, sigma", CASES)
def test_ring_psi_and_derivatives_are_the_reference(name, model, q, sigma):
    sc = _scene(name)
    fast = RingEstimator(sc, model, q, sigma, n=6000, seed=5)
    ref = RefRing(sc, model, q, sigma, n=6000, seed=5)
    np.testing.assert_array_equal(fast.alpha, ref.alpha)   # the same successful pairs
    np.testing.assert_array_equal(fast.kappa, ref.kappa)
    phis = op.grid(72)
    psi, se = fast.evaluate(phis)
    psi_r, se_r = ref.evaluate(phis)
    assert psi_r.max() > 0
    np.testing.assert_allclose(psi, psi_r, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(se, se_r, rtol=1e-12, atol=1e-15)
    for phi in phis[np.argsort(psi_r)[-3:]]:
        d, d_r = np.array(fast.derivatives(float(phi))), np.array(ref.derivatives(float(phi)))
        scale = np.abs(d_r).max()
        np.testing.assert_allclose(d, d_r, rtol=0, atol=1e-12 * scale)
    a, b = op.best_direction(fast), op.best_direction(ref)
    assert a.psi == pytest.approx(b.psi, rel=1e-12)
    assert a.phi == pytest.approx(b.phi, abs=1e-6)


@pytest.mark.parametrize("name, model, q, sigma", CASES[:3])
def test_sampling_and_paper_estimators_are_the_reference(name, model, q, sigma, monkeypatch):
    sc = _scene(name)
    phis = np.linspace(-math.pi, math.pi, 9)

    def both():
        return (SamplingEstimator(sc, model, q, sigma, n=1500, seed=7).evaluate(phis),
                PaperEstimator(sc, model, q, sigma, n=300, seed=8).evaluate(phis))

    fast = both()
    with monkeypatch.context() as m:
        _route_through_reference(m)
        ref = both()
    assert fast[0][0].max() > 0
    for (a, sa), (b, sb) in zip(fast, ref):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(sa, sb)
