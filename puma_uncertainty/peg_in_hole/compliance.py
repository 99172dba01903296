"""Compliant motion against polygonal obstacles: the generalized damper with Coulomb friction.

The robot is commanded along a unit direction ``u`` with speed ``s``.  In free space it moves
along ``u``.  On an edge with outward normal ``n`` and tangent ``t`` (the damper's contact
force must lie in the friction cone, half-angle ``atan(mu)`` about ``n``):

* it **sticks** iff ``|u.t| <= mu * (-u.n)``, i.e. ``u`` lies inside the friction cone around
  the inward normal ``-n`` (angle < atan(mu));
* otherwise it **slides** along ``sign(u.t) t`` with speed ``s (|u.t| - mu |u.n|)`` (the
  damper's velocity with the friction force on the cone's edge);
* a command with ``u.n >= 0`` leaves the edge into free space.

Corners (reached by sliding, or where a new move starts) are resolved by
:func:`resolve_vertex`, with the two incident edges E1 (ending at the vertex) and E2
(starting there):

* convex corner (a left turn of the CCW boundary): if ``u`` points into free space (``u.n1 >= 0``
  or ``u.n2 >= 0``) the robot **leaves** the corner along ``u`` (free flight, which may hit
  another edge later);
* concave corner: free space is the wedge ``u.n1 >= 0 and u.n2 >= 0``; outside it the robot
  is held by both edges;
* otherwise the edge that ``u`` pushes into while pointing away from the corner along it
  (largest ``u.a``, ``a`` the direction away from the corner) decides: stick or slide by the
  friction test on that edge, as above.  When no edge qualifies the robot **sticks in the
  corner** (a concave corner pushed into).

So sliding along an edge to a vertex continues onto the next edge when the command pushes into
it, leaves into free space at convex corners, and sticks in concave corners unless the next edge
can be slid along.

A motion terminates when the robot sticks (the guarded move's termination predicate), when the
time budget is used up (in free space or in contact), or, with an infinite budget, when a free
flight escapes the scene.  Everything is vectorised over many motions in lock-step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from puma_uncertainty.peg_in_hole.geometry import Scene

# modes: the first four are active, the rest terminal for this motion
FREE, EDGE, SLIDE, VERTEX = 0, 1, 2, 3
STUCK, TIME_FREE, TIME_CONTACT, ESCAPED = 4, 5, 6, 7
ACTIVE_MAX = VERTEX

# outcome of a segment's first impact (the paper's four cases), see classify()
NO_CONTACT, STICK_GOAL, SLIDE_TO_GOAL, STICK_ELSEWHERE, SLIDE_AWAY = 0, 1, 2, 3, 4

# resolve_vertex results
LEAVE, STICK, SLIDE_ON = 0, 1, 2


def check_mu(mu: float) -> float:
    mu = float(mu)
    if not np.isfinite(mu) or mu < 0:
        raise ValueError(f"mu={mu!r}: the friction coefficient must be finite and >= 0")
    return mu


@dataclass
class MotionState:
    """State of M motions: position, mode, contact edge, slide sign and speed, exclusions."""

    pos: np.ndarray        # (M, 2)
    mode: np.ndarray       # (M,) int
    edge: np.ndarray       # (M,) contact edge (EDGE, SLIDE) or E1 of the vertex (VERTEX), else -1
    sgn: np.ndarray        # (M,) +-1 slide direction along the edge
    ex1: np.ndarray        # (M,) edges a free flight ignores (it starts on them)
    ex2: np.ndarray
    first: np.ndarray      # (M,) first contact decision: -1 none, STICK or SLIDE_ON

    @staticmethod
    def free(pos: np.ndarray) -> "MotionState":
        m = len(pos)
        neg = np.full(m, -1, dtype=np.int64)
        return MotionState(pos=np.array(pos, dtype=float), mode=np.zeros(m, dtype=np.int64),
                           edge=neg.copy(), sgn=np.ones(m), ex1=neg.copy(), ex2=neg.copy(),
                           first=neg.copy())

    def subset(self, idx: np.ndarray) -> "MotionState":
        return MotionState(*(getattr(self, k)[idx].copy() for k in
                             ("pos", "mode", "edge", "sgn", "ex1", "ex2", "first")))

    def assign(self, idx: np.ndarray, other: "MotionState") -> None:
        for k in ("pos", "mode", "edge", "sgn", "ex1", "ex2", "first"):
            getattr(self, k)[idx] = getattr(other, k)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (..., 2) arrays.

    Written out rather than ``np.sum(a * b, axis=-1)``: a reduction over an axis of length 2
    costs several times the two products, and this is the inner loop of every contact
    decision.  It adds the same two products in the same order, so the value is the same.
    """
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _take_rows(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` for a 2-D ``a`` and integer ``idx``: np.take does it several times faster."""
    return np.take(a, idx, axis=0)


def _row_norms(a: np.ndarray) -> np.ndarray:
    """Row-wise Euclidean norm of (..., 2), the same sum as ``np.linalg.norm(a, axis=-1)``."""
    return np.sqrt(_dot(a, a))


def resolve_vertex(scene: Scene, e1: np.ndarray, u: np.ndarray,
                   mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Decide what a command ``u`` does at the vertex between edge ``e1`` and ``next_edge[e1]``.

    Returns (action, edge, sgn, u.t, u.n): action LEAVE / STICK / SLIDE_ON, and for SLIDE_ON the
    edge to slide along and the sign along its tangent (away from the vertex); ``u.t`` and ``u.n``
    on that edge (the friction test needs them, and so does the slide speed: computed once).
    """
    e2 = scene.next_edge[e1]
    n1, n2 = _take_rows(scene.edge_n, e1), _take_rows(scene.edge_n, e2)
    t1, t2 = _take_rows(scene.edge_t, e1), _take_rows(scene.edge_t, e2)
    un1 = _dot(u, n1)
    un2 = _dot(u, n2)
    convex = scene.convex_end[e1]
    free = np.where(convex, (un1 >= 0) | (un2 >= 0), (un1 >= 0) & (un2 >= 0))
    ua1 = -_dot(u, t1)   # away from the vertex along E1 is -t1
    ua2 = _dot(u, t2)
    c1 = (un1 < 0) & (ua1 > 0)
    c2 = (un2 < 0) & (ua2 > 0)
    pick2 = c2 & (~c1 | (ua2 >= ua1))
    pick1 = c1 & ~pick2
    edge = np.where(pick2, e2, e1)
    sgn = np.where(pick2, 1.0, -1.0)
    ut = _dot(u, _take_rows(scene.edge_t, edge))
    un = _dot(u, _take_rows(scene.edge_n, edge))
    slides = np.abs(ut) > mu * np.abs(un)   # outside the friction cone
    action = np.where(free, LEAVE, np.where((pick1 | pick2) & slides, SLIDE_ON, STICK))
    return action, edge, sgn, ut, un


def advance(scene: Scene, mu: float, state: MotionState, u: np.ndarray, speed: np.ndarray,
            t_left: np.ndarray, max_events: int = 64) -> MotionState:
    """Run the motions of ``state`` (modes FREE/EDGE/VERTEX) under commands ``u`` (M, 2) unit,
    ``speed`` (M,) for ``t_left`` (M,) seconds (inf allowed) until each one terminates.

    ``state`` is updated in place and returned; its modes end in STUCK, TIME_FREE,
    TIME_CONTACT (on ``edge``, sliding when time ran out), or ESCAPED.
    """
    mu = check_mu(mu)
    u = np.asarray(u, dtype=float)
    speed = np.asarray(speed, dtype=float)
    t = np.array(t_left, dtype=float)
    slide_speed = np.zeros(len(u))
    for _ in range(max_events):
        if not np.any(state.mode <= ACTIVE_MAX):
            break
        # one event of each kind per pass, in this order (a flight's contact is decided in the
        # same pass, a slide's vertex too)
        _fly(scene, state, u, speed, t)
        _on_edge(mu, scene, state, u, speed, slide_speed)
        _slide(scene, state, t, slide_speed)
        _at_vertex(mu, scene, state, u, speed, slide_speed)
    # anything still active after max_events (a pathological cycle) is left as timed out
    left = state.mode <= ACTIVE_MAX
    state.mode[left] = np.where(state.edge[left] >= 0, TIME_CONTACT, TIME_FREE)
    return state


def _fly(scene: Scene, state: MotionState, u: np.ndarray, speed: np.ndarray, t: np.ndarray) -> None:
    """Free flight: cast to the first boundary crossing within the time budget ``t`` (updated)."""
    idx = np.nonzero(state.mode == FREE)[0]
    if len(idx) == 0:
        return
    p, ui, ti, vi = _take_rows(state.pos, idx), _take_rows(u, idx), t[idx], speed[idx]
    unbounded = ~np.isfinite(ti)
    reach = np.where(unbounded, 4.0 * scene.diameter + _row_norms(p), vi * ti)
    delta = ui * reach[:, None]
    tau, e = scene.cast(p, delta, state.ex1[idx], state.ex2[idx])
    hit = np.isfinite(tau)
    state.ex1[idx] = -1
    state.ex2[idx] = -1
    tau_c = np.where(hit, tau, 1.0)
    # time consumed by the flight; unbounded budgets stay unbounded
    used = np.where(vi > 0, tau_c * reach / np.maximum(vi, 1e-300), 0.0)
    t[idx] = np.where(unbounded, np.inf, np.maximum(ti - used, 0.0))
    state.pos[idx] = p + delta * tau_c[:, None]
    state.edge[idx] = np.where(hit, e, -1)
    state.mode[idx] = np.where(hit, EDGE, np.where(unbounded, ESCAPED, TIME_FREE))


def _on_edge(mu: float, scene: Scene, state: MotionState, u: np.ndarray, speed: np.ndarray,
             slide_speed: np.ndarray) -> None:
    """On an edge's interior: leave, stick or slide (``slide_speed`` set for the sliders)."""
    idx = np.nonzero(state.mode == EDGE)[0]
    if len(idx) == 0:
        return
    e = state.edge[idx]
    ui = _take_rows(u, idx)
    tn, nn = _take_rows(scene.edge_t, e), _take_rows(scene.edge_n, e)
    ut = _dot(ui, tn)
    un = _dot(ui, nn)
    leave = un >= 0
    abs_ut, mu_un = np.abs(ut), mu * np.abs(un)
    slides = ~leave & (abs_ut > mu_un)
    first = state.first[idx]
    decided = ~leave & (first < 0)
    state.first[idx] = np.where(decided, np.where(slides, SLIDE_ON, STICK), first)
    state.ex1[idx] = np.where(leave, e, -1)
    state.sgn[idx] = np.where(ut >= 0, 1.0, -1.0)
    slide_speed[idx] = speed[idx] * (abs_ut - mu_un)
    state.mode[idx] = np.where(leave, FREE, np.where(slides, SLIDE, STUCK))


def _slide(scene: Scene, state: MotionState, t: np.ndarray, slide_speed: np.ndarray) -> None:
    """Sliding: to the vertex ahead, or until the time ``t`` (updated) is up."""
    idx = np.nonzero(state.mode == SLIDE)[0]
    if len(idx) == 0:
        return
    e = state.edge[idx]
    sg = state.sgn[idx]
    p, ti = _take_rows(state.pos, idx), t[idx]
    # the vertex ahead: edge_b[e] is edge_a[next_edge[e]], so one gather of edge_a
    target = _take_rows(scene.edge_a, np.where(sg > 0, scene.next_edge[e], e))
    dist = _row_norms(target - p)
    vs = slide_speed[idx]
    need = dist / np.maximum(vs, 1e-300)
    reaches = need <= ti
    step = np.where(reaches, dist, vs * ti)
    state.pos[idx] = np.where(reaches[:, None], target, p + (sg * step)[:, None] * _take_rows(scene.edge_t, e))
    t[idx] = np.where(reaches, ti - need, 0.0)
    state.edge[idx] = np.where(reaches, np.where(sg > 0, e, scene.prev_edge[e]), e)
    state.mode[idx] = np.where(reaches, VERTEX, TIME_CONTACT)


def _at_vertex(mu: float, scene: Scene, state: MotionState, u: np.ndarray, speed: np.ndarray,
               slide_speed: np.ndarray) -> None:
    """At a vertex: leave, stick in the corner, or slide onto an incident edge."""
    idx = np.nonzero(state.mode == VERTEX)[0]
    if len(idx) == 0:
        return
    e1 = state.edge[idx]
    ui = _take_rows(u, idx)
    action, e, sg, ut, un = resolve_vertex(scene, e1, ui, mu)
    leave, slide_on = action == LEAVE, action == SLIDE_ON
    first = state.first[idx]
    decided = ~leave & (first < 0)
    state.first[idx] = np.where(decided, np.where(slide_on, SLIDE_ON, STICK), first)
    state.ex1[idx] = np.where(leave, e1, -1)
    state.ex2[idx] = np.where(leave, scene.next_edge[e1], -1)
    slide_speed[idx] = speed[idx] * (np.abs(ut) - mu * np.abs(un))
    state.edge[idx] = np.where(slide_on, e, e1)
    state.sgn[idx] = sg
    state.mode[idx] = np.where(leave, FREE, np.where(slide_on, SLIDE, STUCK))


def resume(state: MotionState) -> MotionState:
    """Prepare a state that ended a move (TIME_FREE / TIME_CONTACT) for the next move."""
    state.mode = np.where(state.mode == TIME_FREE, FREE, np.where(state.mode == TIME_CONTACT, EDGE, state.mode))
    return state


def classify(scene: Scene, mu: float, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """The paper's outcome of aiming from free-space points ``p0`` towards ``p1`` (M, 2).

    If the segment p0 -> p1 crosses the boundary, the robot commanded along its direction
    makes contact; the compliant motion is then continued (noise-free, same command, no time
    limit) until it sticks.  ``STICK_GOAL``: it sticks on the goal at the first contact;
    ``SLIDE_TO_GOAL``: it slides first and ends stuck on the goal ("sliding towards the goal":
    the compliant motion, corners included, leads into the goal); ``STICK_ELSEWHERE`` /
    ``SLIDE_AWAY``: the same ending elsewhere (or escaping).  ``NO_CONTACT`` otherwise.
    """
    p0 = np.asarray(p0, dtype=float)
    d = np.asarray(p1, dtype=float) - p0
    out = np.full(len(p0), NO_CONTACT, dtype=np.int64)
    tau, e = scene.cast(p0, d)
    hit = np.nonzero(np.isfinite(tau))[0]
    if len(hit) == 0:
        return out
    dh = d[hit]
    norm = _row_norms(dh)
    u = dh / norm[:, None]
    state = MotionState.free(p0[hit] + dh * tau[hit, None])
    state.mode[:] = EDGE
    state.edge[:] = e[hit]
    m = len(hit)
    advance(scene, mu, state, u, np.ones(m), np.full(m, np.inf))
    good = state.mode == STUCK
    good[good] = scene.on_goal(state.pos[good])   # distances only where they matter
    stick_first = state.first == STICK
    out[hit] = np.where(good, np.where(stick_first, STICK_GOAL, SLIDE_TO_GOAL),
                        np.where(stick_first, STICK_ELSEWHERE, SLIDE_AWAY))
    return out


def is_success(outcome: np.ndarray) -> np.ndarray:
    return (outcome == STICK_GOAL) | (outcome == SLIDE_TO_GOAL)


def final_rest(scene: Scene, mu: float, state: MotionState, direction: float) -> MotionState:
    """Continue a (single or many) state under a held direction, noise-free, until it terminates."""
    m = len(state.pos)
    u = np.tile([np.cos(direction), np.sin(direction)], (m, 1))
    return advance(scene, mu, resume(state), u, np.ones(m), np.full(m, np.inf))
