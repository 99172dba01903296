"""The compliant generalized damper (ROS-free).

:func:`damper_velocity` — the paper's generalized damper (peg-in-hole section) in Cartesian
space: ``v = v_cmd + A f`` with the contact force f; on a contact whose inward commanded
component is ``v_in``, the tool sticks when the command lies inside the friction cone
(``|v_t| <= mu v_in``, angle to the inward normal below atan(mu)), otherwise it slides with
the tangential velocity ``v_t (1 - mu v_in / |v_t|)`` (Coulomb friction at the steady-state
normal force ``v_in / A``).  The normal motion is the admittance ``-v_in n + A f_n n``, which
regulates the pressing force to ``v_in / A``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["ContactPatch", "damper_velocity"]


@dataclass(frozen=True)
class ContactPatch:
    """One contact (or a cluster with a common normal): outward unit ``normal`` (x, y, z, from the
    environment to the tool, base frame), the total ``normal_force`` [N] >= 0 on the tool."""

    normal: Sequence[float]
    normal_force: float


def damper_velocity(v_cmd: Sequence[float], contacts: Sequence[ContactPatch], mu: float,
                    admittance: float) -> tuple[tuple[float, float, float], str]:
    """The generalized damper's set-point velocity [m/s] (x, y, z) and the contact state.

    Returns (v, state), state one of ``free`` (no active contact), ``stick``, ``slide``,
    ``leave`` (in contact, commanded away from every surface).  ``mu`` >= 0 the friction
    coefficient, ``admittance`` A [m/(N s)] > 0.  Each contact the command pushes into removes
    the inward component of the command (the surface does not move) and replaces it by the
    admittance term -v_in n + A f_n n; the tangential remainder sticks inside the friction cone
    and slides, reduced by the Coulomb friction, outside it.  Patches are treated in the order
    of decreasing inward speed (a corner: the second wall acts on what slides along the first).
    Plain floats: the simulation calls it every control period in contact.
    """
    tx, ty, tz = (float(x) for x in v_cmd)
    if not contacts:
        return (tx, ty, tz), "free"
    order = sorted(contacts, key=lambda c: tx * c.normal[0] + ty * c.normal[1] + tz * c.normal[2])
    px = py = pz = 0.0   # the normal part
    state = "leave"
    for patch in order:
        nx, ny, nz = patch.normal
        v_in = -(tx * nx + ty * ny + tz * nz)
        if v_in <= 0.0:
            # Moving away from (or along) this surface: the admittance only lets it go.
            a = admittance * patch.normal_force
            px, py, pz = px + a * nx, py + a * ny, pz + a * nz
            continue
        vx, vy, vz = tx + v_in * nx, ty + v_in * ny, tz + v_in * nz
        speed_t = math.sqrt(vx * vx + vy * vy + vz * vz)
        a = -v_in + admittance * patch.normal_force
        px, py, pz = px + a * nx, py + a * ny, pz + a * nz
        if speed_t <= mu * v_in:
            # Stuck: keep only the normal regulation of each pressed surface.
            return (px, py, pz), "stick"
        k = 1.0 - mu * v_in / speed_t
        tx, ty, tz = vx * k, vy * k, vz * k
        state = "slide"
    return (tx + px, ty + py, tz + pz), state
