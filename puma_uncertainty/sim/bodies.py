"""The pybullet bodies of the simulation: the arm with its F/T sensor, the fixtures, their contacts.

Wrench convention: the sensor's wrench is the wrench the arm side of the F/T sensor exerts on
everything beyond it (the tool), expressed in the ``ft_sensor`` frame, torque about that frame's
origin.  At rest without contact it holds the tool's weight: |F| = m_tool g, pointing up.  In
quasi-static contact it equals the force the tool exerts on the environment minus the tool's
weight, so that pressing on the table with a normal force N reads F_z = N - m_tool g along the
sensor's z (tool pointing down: z into the table).  pybullet reports the joint reaction about the
child's centre of mass; :func:`sensor_wrench` moves it to the sensor origin.

The simulation samples the sensor at the control-period boundaries, as a controller reads its wrist sensor
at its servo tick before computing the command: a reading between two ticks is the sample of
the latest one (at most one control period old).  Bullet's velocity motors reach each tick's new
joint velocities within one physics step, and in that step and the next the sensor carries the
tool's inertial force: up to 13 N with the control noise at 0.2 m/s (0.01 N three and four steps
after the tick).  A reading there tripped the velocity-profile guard far from any contact.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as p
from pybullet_utils.bullet_client import BulletClient

from puma_uncertainty.robot.arm_spec import ArmSpec
from puma_uncertainty.sim.damper import ContactPatch
from puma_uncertainty.sim.fixture_poses import fixture_bodies
from puma_uncertainty.sim.fixtures import Fixture
from puma_uncertainty.uncertainty.environment import EnvironmentModel

MESH_MARGIN = 0.0


@dataclass(frozen=True)
class ContactState:
    """Contacts of the arm with the fixtures after the last physics step.

    ``force``: total contact force on the arm [N] (base frame); ``normal_force``: sum of the
    normal forces [N]; ``patches``: per common normal; ``fixtures``: names touched.
    """

    in_contact: bool
    normal_force: float
    force: np.ndarray
    patches: tuple[ContactPatch, ...]
    fixtures: tuple[str, ...]
    points: int


@dataclass(frozen=True)
class FixtureState:
    name: str
    nominal: Fixture
    true: Fixture
    offset: np.ndarray


@dataclass(frozen=True)
class ArmBody:
    """The arm as loaded into a pybullet client: its indices, limits and sensor frame."""

    robot: int
    index: dict[str, int]
    """joint name -> pybullet joint index"""
    link_index: dict[str, int]
    """link name -> pybullet link index (the base: -1)"""
    joints: list[int]
    """the chain's joints, in ``spec.joint_names`` order"""
    column: list[int]
    """Jacobian column of each of :attr:`joints` (pybullet orders the movable joints its own way)"""
    columns_in_order: bool
    tool: int
    ft_joint: int
    lower: np.ndarray
    upper: np.ndarray
    effort_limit: np.ndarray
    velocity_limit: np.ndarray
    ft_com_rot: np.ndarray
    """rotation of the sensor child's centre-of-mass frame (where pybullet reports the reaction)"""
    ft_com_rot_identity: bool
    ft_com_list: list[float]
    """the sensor child's centre of mass in its link frame [m]"""


def load_arm(pb: BulletClient, spec: ArmSpec) -> ArmBody:
    """Load ``spec``'s URDF (fixed base), index it against the spec, enable the F/T sensor and
    zero pybullet's default damping (ValueError when the URDF does not match the spec)."""
    try:
        robot = pb.loadURDF(str(spec.urdf), useFixedBase=True,
                            flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER)
    except p.error as error:
        raise ValueError(f"robot {spec.name!r}: pybullet cannot load {spec.urdf} ({error})") from None
    index: dict[str, int] = {}
    link_index: dict[str, int] = {spec.base_link: -1}
    movable: list[int] = []
    for j in range(pb.getNumJoints(robot)):
        info = pb.getJointInfo(robot, j)
        index[info[1].decode()] = j
        link_index[info[12].decode()] = j
        if info[2] != p.JOINT_FIXED:
            movable.append(j)
    missing = [n for n in spec.joint_names + (spec.sensor_joint,) if n not in index]
    missing += [n for n in (spec.tool_link, spec.sensor_link) if n not in link_index]
    if missing:
        raise ValueError(f"robot {spec.name!r}: {', '.join(map(repr, missing))} not found in {spec.urdf}")
    joints = [index[name] for name in spec.joint_names]
    if sorted(movable) != sorted(joints):
        raise ValueError(f"robot {spec.name!r}: movable joints off the chain {list(spec.joint_names)} in "
                         f"{spec.urdf}")
    dofs = sorted(movable)
    column = [dofs.index(j) for j in joints]
    ft_joint = index[spec.sensor_joint]
    ft_link = ft_joint   # pybullet: a joint's child link has the joint's index
    infos = [pb.getJointInfo(robot, j) for j in joints]
    pb.enableJointForceTorqueSensor(robot, ft_joint, True)
    dyn = pb.getDynamicsInfo(robot, ft_link)
    ft_com_rot = np.array(p.getMatrixFromQuaternion(dyn[4])).reshape(3, 3)
    for link in range(-1, pb.getNumJoints(robot)):
        pb.changeDynamics(robot, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
    return ArmBody(
        robot=robot, index=index, link_index=link_index, joints=joints, column=column,
        columns_in_order=column == list(range(len(joints))), tool=link_index[spec.tool_link], ft_joint=ft_joint,
        # A continuous joint (pybullet: lower > upper) has no limits.
        lower=np.array([i[8] if i[8] <= i[9] else -math.inf for i in infos]),
        upper=np.array([i[9] if i[8] <= i[9] else math.inf for i in infos]),
        effort_limit=np.array([i[10] for i in infos]), velocity_limit=np.array([i[11] for i in infos]),
        ft_com_rot=ft_com_rot, ft_com_rot_identity=bool(np.array_equal(ft_com_rot, np.eye(3))),
        ft_com_list=np.array(dyn[3]).tolist(),
    )


def tool_jacobian(calculate_jacobian: Callable[..., Any], arm: ArmBody, q: Sequence[float]) -> np.ndarray:
    """The tool's geometric Jacobian (6 x n, rows v then omega) at joint positions ``q``;
    ``calculate_jacobian``: the arm's client's ``calculateJacobian``, bound once (a control-step call)."""
    n_dof = len(arm.joints)
    zeros = [0.0] * n_dof
    if arm.columns_in_order:
        qs = [float(x) for x in q]
    else:
        qs = [0.0] * n_dof
        for c, x in zip(arm.column, q):
            qs[c] = float(x)
    lin, ang = calculate_jacobian(arm.robot, arm.tool, [0.0, 0.0, 0.0], qs, zeros, zeros)
    jac = np.array(lin + ang)
    return jac if arm.columns_in_order else jac[:, arm.column]


def sensor_wrench(arm: ArmBody, raw: Sequence[float]) -> list[float]:
    """The wrench at the sensor origin, ``ft_sensor`` frame, from pybullet's raw joint reaction."""
    if arm.ft_com_rot_identity:
        fx, fy, fz, mx, my, mz = raw
    else:
        f = arm.ft_com_rot @ np.array(raw[:3])
        m = arm.ft_com_rot @ np.array(raw[3:])
        (fx, fy, fz), (mx, my, mz) = f.tolist(), m.tolist()
    rx, ry, rz = arm.ft_com_list
    # moment about the sensor origin = moment about the centre of mass + r_com x F
    return [fx, fy, fz, mx + ry * fz - rz * fy, my + rz * fx - rx * fz, mz + rx * fy - ry * fx]


def draw_fixtures(fixtures: Sequence[Fixture], env: EnvironmentModel, rng: np.random.Generator) -> list[FixtureState]:
    """Each fixture at its nominal pose plus an offset drawn from ``env`` (in order)."""
    states: list[FixtureState] = []
    for nominal in fixtures:
        offset = env.sample_offset(np.asarray(nominal.position, dtype=float), rng)
        states.append(FixtureState(nominal.name, nominal, nominal.moved(offset), offset))
    return states


def build_fixtures(pb: BulletClient, states: Sequence[FixtureState], gui: bool) -> dict[int, str]:
    """The fixtures of ``states`` where they were drawn, as static bodies: body id -> fixture name
    (in :func:`~puma_uncertainty.sim.fixture_poses.fixture_bodies` order, as :func:`move_fixtures` takes them)."""
    bodies: dict[int, str] = {}
    for state in states:
        for piece in fixture_bodies(state.true):
            if piece.kind == "box":
                shape = pb.createCollisionShape(p.GEOM_BOX, halfExtents=piece.geometry.tolist())
                visual = pb.createVisualShape(p.GEOM_BOX, halfExtents=piece.geometry.tolist(),
                                             rgbaColor=[0.6, 0.45, 0.3, 1.0]) if gui else -1
            else:
                verts = piece.geometry.tolist()
                shape = pb.createCollisionShape(p.GEOM_MESH, vertices=verts)
                visual = pb.createVisualShape(p.GEOM_MESH, vertices=verts, rgbaColor=[0.3, 0.5, 0.7, 1.0]) if gui else -1
            body = pb.createMultiBody(0.0, shape, visual, basePosition=piece.position.tolist(),
                                     baseOrientation=piece.orientation.tolist())
            if piece.kind == "mesh":
                # Convex hulls get an outward collision margin (~1 mm) by default: the
                # surface must be where the polygon says.
                pb.changeDynamics(body, -1, collisionMargin=MESH_MARGIN)
            bodies[body] = state.name
    return bodies


def move_fixtures(pb: BulletClient, bodies: dict[int, str], states: Sequence[FixtureState]) -> None:
    """Put the bodies :func:`build_fixtures` made (of fixtures with the same shapes) where ``states`` has them."""
    pieces = [piece for state in states for piece in fixture_bodies(state.true)]
    if len(pieces) != len(bodies):
        raise ValueError(f"{len(pieces)} fixture pieces for {len(bodies)} bodies: the fixtures' shapes changed")
    for body, piece in zip(bodies, pieces):
        pb.resetBasePositionAndOrientation(body, piece.position.tolist(), piece.orientation.tolist())


def apply_contact_dynamics(pb: BulletClient, robot: int, bodies: dict[int, str], friction: float, stiffness: float,
                           damping: float) -> None:
    """Friction mu, contact stiffness and damping of the fixtures; no restitution."""
    for body in bodies:
        pb.changeDynamics(body, -1, lateralFriction=friction, spinningFriction=0.0, rollingFriction=0.0,
                         contactStiffness=stiffness, contactDamping=damping, restitution=0.0)
    # Bullet multiplies the two bodies' friction coefficients: the arm's 1 leaves mu.
    for link in range(-1, pb.getNumJoints(robot)):
        pb.changeDynamics(robot, link, lateralFriction=1.0, restitution=0.0)


NO_CONTACT = ContactState(False, 0.0, np.zeros(3), (), (), 0)
NO_CONTACT.force.setflags(write=False)


def contact_state(points: Sequence[Any], bodies: dict[int, str]) -> ContactState:
    """Contacts of the arm with the fixtures (normals clustered within 20 degrees), from pybullet's
    contact points of the arm (``getContactPoints(bodyA=arm)``)."""
    if not points:
        return NO_CONTACT   # the common case in free motion: nothing to sum
    clusters: list[list[Any]] = []   # [normal sum, force sum, first normal]
    fx = fy = fz = 0.0
    total = 0.0
    touched: set[str] = set()
    count = 0
    for pt in points:
        name = bodies.get(pt[2])
        if name is None:
            continue
        fn = max(0.0, float(pt[9]))
        if fn <= 0.0 and pt[8] > 0.0:
            continue  # within the contact threshold but not touching
        count += 1
        touched.add(name)
        n, f1, d1, f2, d2 = pt[7], pt[10], pt[11], pt[12], pt[13]
        total += fn
        fx += fn * n[0] + f1 * d1[0] + f2 * d2[0]
        fy += fn * n[1] + f1 * d1[1] + f2 * d2[1]
        fz += fn * n[2] + f1 * d1[2] + f2 * d2[2]
        w = max(fn, 1e-9)
        for cl in clusters:
            c = cl[2]
            if c[0] * n[0] + c[1] * n[1] + c[2] * n[2] > 0.94:
                s = cl[0]
                s[0] += w * n[0]
                s[1] += w * n[1]
                s[2] += w * n[2]
                cl[1] += fn
                break
        else:
            clusters.append([[w * n[0], w * n[1], w * n[2]], fn, n])
    if count == 0:
        return NO_CONTACT
    patches = []
    for (sx, sy, sz), fn, _ in clusters:
        norm = math.sqrt(sx * sx + sy * sy + sz * sz)
        patches.append(ContactPatch((sx / norm, sy / norm, sz / norm), fn))
    return ContactState(True, total, np.array([fx, fy, fz]), tuple(patches), tuple(sorted(touched)), count)


def fixture_overlaps(pb: BulletClient, robot: int, bodies: dict[int, str], link_index: dict[str, int],
                     margin: float) -> list[tuple[str, str]]:
    """(fixture, link) pairs closer than ``margin`` [m] now (penetrating for 0)."""
    names = {v: k for k, v in link_index.items()}
    out = []
    for body, fixture in bodies.items():
        for pt in pb.getClosestPoints(robot, body, margin):
            if pt[8] < margin:
                pair = (fixture, names.get(pt[3], str(pt[3])))
                if pair not in out:
                    out.append(pair)
    return out
