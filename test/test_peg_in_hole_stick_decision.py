"""The 2-D model and puma_sim decide stick or slide on the same quantity: the commanded move with
its control noise (eq. 7's aim), for the same noise draw.

A move pushes into the notch's top face at an angle just inside the friction cone; a noise draw
turns its aim just outside (and, the other way round, a move just outside is turned inside).
The 2-D model (``peg_in_hole.trials.execute`` with that draw) and puma_sim's set-point generator
with ``noise_model`` ``aimed`` and its generalized damper (``sim.setpoint``, ``sim.damper``)
must agree; the noise-free command, which the damper was given before, decides the other way.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from puma_uncertainty.peg_in_hole import compliance as cp
from puma_uncertainty.peg_in_hole import paper_setting
from puma_uncertainty.peg_in_hole.trials import execute
from puma_uncertainty.protocols.peg_in_hole import PlaneMap
from puma_uncertainty.sim.damper import ContactPatch, damper_velocity
from puma_uncertainty.sim.setpoint import ToolSetpoint

MODEL = paper_setting.PAPER_MODEL
PLANE = PlaneMap(scale=0.08)
CONE = math.atan(MODEL.mu)   # half-angle about the top face's inward normal -y
START = np.array([-1.5, 0.3])   # above the top face y = 0, far from the notch


def _aim_turn(phi: float, turn: float) -> np.ndarray:
    """The standard normal pair whose noise turns move ``phi``'s aim by ``turn`` [rad] at the
    same length (the model's target v dt (cos, sin) + sigma_m sqrt(v dt) z)."""
    step = MODEL.v * MODEL.dt
    want = step * np.array([math.cos(phi + turn), math.sin(phi + turn)])
    return (want - step * np.array([math.cos(phi), math.sin(phi)])) / (MODEL.sigma_m * math.sqrt(step))


def _model_sticks(phi: float, z: np.ndarray) -> bool:
    scene = paper_setting.scene("notch")
    result = execute(scene, MODEL, START[None], np.array([[phi]]), z.reshape(1, 1, 2))
    assert result.mode[0] in (cp.STUCK, cp.TIME_CONTACT), "the move must reach the top face"
    return bool(result.mode[0] == cp.STUCK)


def _sim_state(phi: float, z: np.ndarray, with_noise: bool) -> str:
    """puma_sim's damper state on the top face (a wall of the fixture, outward normal +y)."""
    sim = PLANE.sim_model(MODEL)
    sp = ToolSetpoint()
    sp.command((sim["v"] * math.cos(phi), sim["v"] * math.sin(phi), 0.0), (0.0, 0.0, 0.0), 10**9)
    sp.v_eff = sp.velocity   # at speed
    sp.aim_command(sim["sigma_m"], sim["dt"], [float(z[0]), float(z[1]), 0.0])
    motion = sp.motion() if with_noise else sp.v_eff
    return damper_velocity(motion, [ContactPatch((0.0, 1.0, 0.0), 5.0)], MODEL.mu, 1e-3)[1]


@pytest.mark.parametrize("inside, turn", [(True, 0.08), (False, -0.08)])
def test_a_draw_across_the_cones_edge_gets_one_decision_in_both(inside, turn):
    # just inside (or outside) the cone about the inward normal -y, turned across its edge by the draw
    phi = -math.pi / 2 + (CONE - 0.03 if inside else CONE + 0.03)
    z = _aim_turn(phi, turn)
    model_sticks = _model_sticks(phi, z)
    assert model_sticks is (not inside)       # the model decides on the noisy aim
    assert _sim_state(phi, z, with_noise=True) == ("stick" if model_sticks else "slide")
    # the noise-free command, what puma_sim's damper decided on before: the other decision
    assert _sim_state(phi, z, with_noise=False) == ("stick" if inside else "slide")


def test_without_noise_both_decide_as_the_friction_cone_says():
    zero = np.zeros(2)
    for offset in (-0.2, -0.03, 0.03, 0.2):
        phi = -math.pi / 2 + CONE + offset
        sticks = offset < 0
        assert _model_sticks(phi, zero) is sticks
        assert _sim_state(phi, zero, with_noise=True) == ("stick" if sticks else "slide")
