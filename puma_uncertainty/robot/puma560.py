"""PUMA-560 published parameters: the single source of truth for kinematics and the URDF.

Kinematics and link-side dynamics are the consensus values of Corke & Armstrong-Helouvry,
"A search for consensus among model parameters reported for the PUMA 560 robot" (ICRA 1994),
which build on Armstrong, Khatib & Burdick (1986); joint limits after Wang & Chen (IEEE T-RA 7(4),
1991).  See ``../shared/reference/puma560.md``.

Conventions (SI units, radians):

* Standard (distal) DH: ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, all joint offsets 0.
  DH frame 0 is the mounting surface (pedestal included, the shoulder is at ``z = d1``);
  gravity is ``-9.81 m/s^2`` along base z.  ``d6 = 0``: DH frame 6 sits at the wrist centre.
* Centres of mass are given in DH frame ``i`` (the distal frame of joint ``i``); inertias are about
  the centre of mass with axes parallel to DH frame ``i``; products of inertia are 0.

What the simulation leaves out (the URDF has no armature or friction model that pybullet uses):

* the reflected motor inertia ``G^2 Jm`` (0.78, 2.33, 0.58, 0.19, 0.17, 0.19 kg m^2), a large share
  of the real arm's effective inertia about each joint axis;
* viscous and Coulomb friction of the drive train (published, motor side, in the reference);
* joint compliance, backlash, and the coupling of the wrist drives.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

N_JOINTS = 6
GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravity in the base frame [m/s^2]."""

JOINT_NAMES: tuple[str, ...] = tuple(f"joint_{i}" for i in range(1, N_JOINTS + 1))


@dataclass(frozen=True)
class DHRow:
    """One row of the standard DH table: ``A = Rz(theta) Tz(d) Tx(a) Rx(alpha)``, theta = q."""

    a: float
    """link length [m]"""
    d: float
    """link offset [m]"""
    alpha: float
    """link twist [rad]"""
    lower: float
    """lower joint limit [rad]"""
    upper: float
    """upper joint limit [rad]"""


def _deg(x: float) -> float:
    return math.radians(x)


DH: tuple[DHRow, ...] = (
    DHRow(a=0.0, d=0.67183, alpha=math.pi / 2, lower=_deg(-160.0), upper=_deg(160.0)),
    DHRow(a=0.4318, d=0.0, alpha=0.0, lower=_deg(-45.0), upper=_deg(225.0)),
    DHRow(a=0.0203, d=0.15005, alpha=-math.pi / 2, lower=_deg(-225.0), upper=_deg(45.0)),
    DHRow(a=0.0, d=0.4318, alpha=math.pi / 2, lower=_deg(-110.0), upper=_deg(170.0)),
    DHRow(a=0.0, d=0.0, alpha=-math.pi / 2, lower=_deg(-100.0), upper=_deg(100.0)),
    DHRow(a=0.0, d=0.0, alpha=0.0, lower=_deg(-266.0), upper=_deg(266.0)),
)
"""Standard DH table of the PUMA-560, joints 1..6."""

DH_A = np.array([r.a for r in DH])
DH_D = np.array([r.d for r in DH])
DH_ALPHA = np.array([r.alpha for r in DH])
Q_LOWER = np.array([r.lower for r in DH])
Q_UPPER = np.array([r.upper for r in DH])

# Joint velocity limits [rad/s]: the PUMA 560/600 benchmark limits of Lin, Chang & Luh,
# "Formulation and optimization of cubic polynomial joint trajectories for industrial robots",
# IEEE T-AC 28(12), 1983 (100, 95, 100, 150, 130, 110 deg/s; accelerations 45, 40, 75, 70, 90,
# 80 deg/s^2).  They are conservative against the motors' no-load speed over |G| and keep the
# tool below ~1 m/s, the speed Unimation quotes for the arm.
VELOCITY_LIMIT = np.radians([100.0, 95.0, 100.0, 150.0, 130.0, 110.0])

# Joint effort limits [N m]: the peak joint torques commonly quoted for the PUMA 560 in
# time-optimal-control studies (97.6, 186.4, 89.4, 24.2, 20.1, 21.3 N m).  They equal a peak
# motor torque of ~1.6-1.7 N m (joints 1-3) and ~0.28-0.32 N m (joints 4-6) times |G| below, and
# exceed the static gravity load of the model with its sensor and tool (max ~50 N m at joint 2)
# by a wide margin.  Quoted from the literature, not from a Unimation data sheet.
EFFORT_LIMIT = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])


@dataclass(frozen=True)
class LinkInertia:
    """Link-side dynamics of one link, in DH frame ``i`` (see the module docstring)."""

    mass: float
    """[kg]"""
    com: tuple[float, float, float]
    """centre of mass in DH frame i [m]"""
    inertia: tuple[float, float, float]
    """Ixx, Iyy, Izz about the COM, axes parallel to DH frame i [kg m^2]"""


PUBLISHED_LINKS: tuple[LinkInertia, ...] = (
    LinkInertia(0.0, (0.0, 0.0, 0.0), (0.0, 0.35, 0.0)),
    LinkInertia(17.4, (-0.3638, 0.006, 0.2275), (0.13, 0.524, 0.539)),
    LinkInertia(4.8, (-0.0203, -0.0141, 0.070), (0.066, 0.086, 0.0125)),
    LinkInertia(0.82, (0.0, 0.019, 0.0), (1.8e-3, 1.3e-3, 1.8e-3)),
    LinkInertia(0.34, (0.0, 0.0, 0.0), (0.3e-3, 0.4e-3, 0.3e-3)),
    LinkInertia(0.09, (0.0, 0.0, 0.032), (0.15e-3, 0.15e-3, 0.04e-3)),
)
"""The published link-side dynamics of links 1..6, verbatim (COM and inertia in DH frame i)."""

# What the simulation uses differs from the published table in two places, both because a
# physics engine needs physically realisable mass properties (pybullet zeroes an inertia tensor
# whose principal moments violate the triangle inequality I_a + I_b >= I_c):
# * link 1: no mass was published (it enters no joint torque of a fixed-base arm: its COM is on
#   the vertical waist axis).  A nominal positive mass; Iyy (about y1 = z0, the waist axis) keeps
#   its 0.35 kg m^2; Ixx = Izz = 0.18 >= 0.35 / 2 make the tensor realisable.  Link 1 only ever
#   turns about the waist axis, so these two have no effect on the motion.
# * link 3: the published (0.066, 0.086, 0.0125) violates Ixx + Izz >= Iyy.  Ixx is raised to
#   0.074 (+12 %); Iyy, the moment about the axis parallel to the shoulder and elbow axes that
#   dominates joint 2/3 dynamics, keeps its published value.
LINK1_NOMINAL_MASS = 0.5
LINKS: tuple[LinkInertia, ...] = (
    LinkInertia(LINK1_NOMINAL_MASS, (0.0, 0.0, 0.0), (0.18, 0.35, 0.18)),
    PUBLISHED_LINKS[1],
    LinkInertia(4.8, (-0.0203, -0.0141, 0.070), (0.074, 0.086, 0.0125)),
    *PUBLISHED_LINKS[3:],
)
"""The link-side dynamics the model and URDF use, links 1..6 (COM and inertia in DH frame i)."""


NAMED_CONFIGURATIONS: Mapping[str, np.ndarray] = MappingProxyType(
    {
        "qz": np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),  # zero angles, arm in an L
        "qr": np.array([0.0, math.pi / 2, -math.pi / 2, 0.0, 0.0, 0.0]),  # arm straight up
        "qs": np.array([0.0, 0.0, -math.pi / 2, 0.0, 0.0, 0.0]),  # arm stretched along x
        "qn": np.array([0.0, math.pi / 4, -math.pi, 0.0, math.pi / 4, 0.0]),  # nominal table-top
    }
)
"""The named configurations of the PUMA-560 [rad] (arrays: copy before modifying)."""
for _q in NAMED_CONFIGURATIONS.values():
    _q.setflags(write=False)

HOME: tuple[float, ...] = (0.0, math.pi / 4, -math.pi, 0.0, -math.pi / 4, 0.0)
"""The simulation's home [rad]: qn with the wrist pitched so the tool points straight down
(tool0 at about (0.596, -0.150, 0.468) m, orientation :data:`TOOL_DOWN`)."""
TOOL_DOWN: tuple[tuple[float, float, float], ...] = ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0))
"""tool0's orientation at :data:`HOME`, tool z = -base z: Ry(pi) (rows)."""


# --- Beyond the wrist centre: flange, force/torque sensor, tool (all along DH frame 6 z) --------

@dataclass(frozen=True)
class Cylinder:
    """A solid cylinder along z from ``z0`` to ``z0 + length`` of its frame, uniform density."""

    radius: float
    """[m]"""
    length: float
    """[m]"""
    mass: float
    """[kg]; 0 for geometry without mass"""

    def inertia(self) -> tuple[float, float, float]:
        """Ixx, Iyy, Izz about its centre [kg m^2]."""
        side = self.mass * (3.0 * self.radius**2 + self.length**2) / 12.0
        return side, side, 0.5 * self.mass * self.radius**2


FLANGE_OFFSET = 0.05625
"""Wrist centre -> tool mounting flange along z6 [m] (the PUMA-560's flange distance, 2.215 in).
The flange itself belongs to link 6 (its mass is in the published link-6 data)."""

FT_SENSOR = Cylinder(radius=0.0377, length=0.0333, mass=0.255)
"""The wrist force/torque sensor, mounted on the flange: a disc sized like an ATI Gamma
(75.4 mm diameter, 33.3 mm thick, 0.255 kg, ATI data sheet).  Its whole mass is counted on the
arm side of the measuring frame, which lies on its tool-side face."""

TOOL = Cylinder(radius=0.01, length=0.1, mass=0.25)
"""The tool: a steel peg/probe, 20 mm diameter, 0.1 m long (7850 kg/m^3 -> 0.247 kg, rounded),
mounted on the sensor's tool-side face; ``tool0`` is at its tip."""

FT_SENSOR_OFFSET = FLANGE_OFFSET + FT_SENSOR.length
"""Wrist centre -> force/torque sensor measuring frame (its tool-side face) along z6 [m]."""

TOOL_OFFSET = FT_SENSOR_OFFSET + TOOL.length
"""Wrist centre -> tool tip ``tool0`` along z6 [m]; tool0 has the orientation of DH frame 6."""

PAYLOAD: tuple[tuple[str, float, float], ...] = (
    ("ft_sensor_body", FT_SENSOR.mass, FLANGE_OFFSET + 0.5 * FT_SENSOR.length),
    ("tool", TOOL.mass, FT_SENSOR_OFFSET + 0.5 * TOOL.length),
)
"""Point masses beyond the wrist centre: (name, mass [kg], COM distance along z6 [m])."""
