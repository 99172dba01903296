"""PUMA-560 kinematics and static gravity load from the tables of :mod:`.puma560` (ROS-free).

Conventions: SI units (m, rad, N m), base frame = DH frame 0 (the mounting surface), standard DH
``A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.  ``tool0`` is the tool tip, ``TOOL_OFFSET`` along
z of DH frame 6 (the wrist centre) with frame 6's orientation.  Twists and Jacobians stack the
linear part first: ``[v; omega]`` in the base frame.

Joint-space functions accept one configuration ``q`` of shape ``(6,)`` or a batch ``(..., 6)``
and return arrays with the same leading shape.  :class:`PumaKinematics` puts the DH model behind
the one kinematics interface of every arm (``robot.ik.ChainKinematics``).  Bad input raises ``ValueError`` naming the
argument.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from puma_uncertainty.robot import puma560 as P
from puma_uncertainty.robot.ik import ChainKinematics, IKResult, solve_ik

Array = NDArray[np.float64]

TOOL_TRANSFORM: Array = np.eye(4)
TOOL_TRANSFORM[2, 3] = P.TOOL_OFFSET
TOOL_TRANSFORM.setflags(write=False)
"""Fixed transform DH frame 6 -> tool0 (pure translation along z6)."""

# Manipulability-based damping (Nakamura & Hanafusa 1986): lambda^2 = LAMBDA_MAX^2 (1 - (w/W0)^2)
# below W0, 0 above.  w = sqrt(det(J J^T)); for the 6x6 Jacobian this is |det J|, which does not
# depend on the reference point on the tool.  Over uniform random configurations inside the limits
# the median |det J| is ~0.03 (qn: 0.079); W0 = 5e-3 (~15th percentile) damps only near a
# singularity: the wrist (q5 = 0, as at qz, qr, qs), the stretched elbow, the shoulder.
W0_DEFAULT = 5e-3
LAMBDA_MAX_DEFAULT = 0.05


def _as_q(q: ArrayLike, name: str = "q") -> Array:
    """q as a float array of shape (..., 6), finite, else ValueError naming the argument."""
    try:
        arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric with last dimension {P.N_JOINTS}, got {q!r}") from exc
    if arr.ndim == 0 or arr.shape[-1] != P.N_JOINTS:
        raise ValueError(f"{name} must have last dimension {P.N_JOINTS}, got shape {arr.shape}: {q!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {q!r}")
    return arr


def _as_vector(x: ArrayLike, n: int, name: str) -> Array:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric vector of length {n}, got {x!r}") from exc
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got shape {arr.shape}: {x!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return arr


def dh_transform(a: float, d: float, alpha: float, theta: ArrayLike) -> Array:
    """Standard DH transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``; theta scalar or array -> (..., 4, 4)."""
    th = np.asarray(theta, dtype=float)
    if not np.all(np.isfinite(th)):
        raise ValueError(f"theta must be finite, got {theta!r}")
    for name, v in (("a", a), ("d", d), ("alpha", alpha)):
        if not np.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v!r}")
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.cos(alpha), np.sin(alpha)
    out = np.zeros(th.shape + (4, 4))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2], out[..., 0, 3] = ct, -st * ca, st * sa, a * ct
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2], out[..., 1, 3] = st, ct * ca, -ct * sa, a * st
    out[..., 2, 1], out[..., 2, 2], out[..., 2, 3] = sa, ca, d
    out[..., 3, 3] = 1.0
    return out


def dh_frames(q: ArrayLike) -> Array:
    """Poses of DH frames 0..6 in the base frame, shape (..., 7, 4, 4); frame 6 = wrist centre = link_6."""
    qa = _as_q(q)
    frames = np.empty(qa.shape[:-1] + (P.N_JOINTS + 1, 4, 4))
    frames[..., 0, :, :] = np.eye(4)
    for i in range(P.N_JOINTS):
        a_i = dh_transform(P.DH_A[i], P.DH_D[i], P.DH_ALPHA[i], qa[..., i])
        frames[..., i + 1, :, :] = frames[..., i, :, :] @ a_i
    return frames


def wrist_pose(q: ArrayLike) -> Array:
    """Pose of DH frame 6 (the wrist centre, URDF ``link_6``) in the base frame, (..., 4, 4)."""
    return dh_frames(q)[..., -1, :, :]


def tool_pose(q: ArrayLike) -> Array:
    """Pose of ``tool0`` (the tool tip) in the base frame, (..., 4, 4)."""
    return wrist_pose(q) @ TOOL_TRANSFORM


def jacobian(q: ArrayLike, tool_offset: float = P.TOOL_OFFSET) -> Array:
    """Geometric Jacobian of a point ``tool_offset`` along z6 (default ``tool0``), base frame.

    Shape (..., 6, 6); rows ``[v; omega]``: column i is ``[z_{i-1} x (p - o_{i-1}); z_{i-1}]``.
    ``tool_offset=0`` gives the wrist centre's Jacobian.
    """
    if not np.isfinite(tool_offset):
        raise ValueError(f"tool_offset must be finite, got {tool_offset!r}")
    frames = dh_frames(q)
    z = frames[..., :-1, :3, 2]  # (..., 6, 3): joint axes z_0..z_5
    o = frames[..., :-1, :3, 3]  # (..., 6, 3): their origins
    p = frames[..., -1, :3, 3] + tool_offset * frames[..., -1, :3, 2]
    jv = np.cross(z, p[..., None, :] - o)  # (..., 6, 3)
    return np.concatenate([np.swapaxes(jv, -1, -2), np.swapaxes(z, -1, -2)], axis=-2)


def manipulability(jac: ArrayLike) -> float:
    """Yoshikawa's measure ``sqrt(det(J J^T))`` of an m x n Jacobian (m <= n)."""
    j = np.asarray(jac, dtype=float)
    if j.ndim != 2 or j.shape[0] > j.shape[1] or not np.all(np.isfinite(j)):
        raise ValueError(f"jac must be a finite m x n matrix with m <= n, got shape {j.shape}")
    return float(np.sqrt(max(np.linalg.det(j @ j.T), 0.0)))


def damping(w: float, w0: float = W0_DEFAULT, lambda_max: float = LAMBDA_MAX_DEFAULT) -> float:
    """Damping factor lambda for manipulability ``w``: 0 at ``w >= w0``, growing to ``lambda_max`` at 0."""
    if not (w0 > 0 and np.isfinite(w0)):
        raise ValueError(f"w0 must be positive and finite, got {w0!r}")
    if not (lambda_max >= 0 and np.isfinite(lambda_max)):
        raise ValueError(f"lambda_max must be >= 0 and finite, got {lambda_max!r}")
    if w >= w0:
        return 0.0
    return float(lambda_max * np.sqrt(1.0 - (w / w0) ** 2))


def dls_step(jac: ArrayLike, error: ArrayLike, w0: float = W0_DEFAULT,
             lambda_max: float = LAMBDA_MAX_DEFAULT) -> Array:
    """Damped-least-squares joint step ``J^T (J J^T + lambda^2 I)^-1 e``.

    ``jac`` is m x n (m <= n), ``error`` the task-space error/twist (m,).  lambda comes from
    :func:`damping` of the manipulability of ``jac``; away from singularities this is the
    minimum-norm least-squares step, near them the step stays bounded by ``|e| / (2 lambda)``.
    """
    j = np.asarray(jac, dtype=float)
    if j.ndim != 2 or j.shape[0] > j.shape[1] or not np.all(np.isfinite(j)):
        raise ValueError(f"jac must be a finite m x n matrix with m <= n, got shape {j.shape}")
    e = _as_vector(error, j.shape[0], "error")
    lam = damping(manipulability(j), w0, lambda_max)
    jjt = j @ j.T + lam**2 * np.eye(j.shape[0])
    # lstsq, not solve: at an exact singularity with lambda_max = 0 the system is singular.
    return j.T @ np.linalg.lstsq(jjt, e, rcond=None)[0]


def orientation_error(r_target: ArrayLike, r_current: ArrayLike) -> Array:
    """Rotation vector (axis * angle) of ``R_target R_current^T``, base frame [rad]."""
    rt, rc = np.asarray(r_target, dtype=float), np.asarray(r_current, dtype=float)
    return Rotation.from_matrix(rt @ rc.T).as_rotvec()


def _check_rotation(r: ArrayLike, name: str) -> Array:
    m = np.asarray(r, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"{name} must be a finite 3x3 rotation matrix, got {r!r}")
    if not (np.allclose(m @ m.T, np.eye(3), atol=1e-6) and np.linalg.det(m) > 0):
        raise ValueError(f"{name} must be a rotation matrix (orthonormal, det +1), got {r!r}")
    return m


def inverse_kinematics(
    position: ArrayLike,
    rotation: ArrayLike | None = None,
    q0: ArrayLike | None = None,
    *,
    tol: float = 1e-9,
    rot_tol: float = 1e-9,
    max_iterations: int = 300,
    restarts: int = 8,
    seed: int = 0,
    max_step: float = 0.3,
) -> IKResult:
    """Numeric IK of ``tool0``: reach ``position`` [m] (and ``rotation``, 3x3, if given).

    Damped-least-squares iterations (:func:`~puma_uncertainty.robot.ik.solve_ik` with
    :func:`dls_step`) on the 3x6 (position only) or 6x6 Jacobian, each step limited to
    ``max_step`` rad and clipped to the joint limits, so every iterate respects them.  If a start
    stalls (e.g. against a limit), it restarts from seeded random configurations inside the
    limits.  Returns the best result; ``success`` says whether it is within ``tol`` [m] /
    ``rot_tol`` [rad].
    """
    p_t = _as_vector(position, 3, "position")
    r_t = None if rotation is None else _check_rotation(rotation, "rotation")
    start = P.NAMED_CONFIGURATIONS["qn"].copy() if q0 is None else _as_q(q0, "q0").copy()
    if start.shape != (P.N_JOINTS,):
        raise ValueError(f"q0 must have shape ({P.N_JOINTS},), got {start.shape}")
    rows = slice(0, 3) if r_t is None else slice(0, 6)

    def residual(q: Array) -> tuple[Array, float, float]:
        pose = tool_pose(q)
        e_p = p_t - pose[:3, 3]
        e = e_p if r_t is None else np.concatenate([e_p, orientation_error(r_t, pose[:3, :3])])
        return e, float(np.linalg.norm(e_p)), 0.0 if r_t is None else float(np.linalg.norm(e[3:]))

    return solve_ik(residual, lambda q: jacobian(q)[rows], dls_step, start, P.Q_LOWER, P.Q_UPPER,
                    (P.Q_LOWER, P.Q_UPPER), tol=tol, rot_tol=rot_tol, max_iterations=max_iterations,
                    restarts=restarts, seed=seed, max_step=max_step)


class PumaKinematics(ChainKinematics):
    """The PUMA-560's DH model behind the :class:`~puma_uncertainty.robot.ik.ChainKinematics`
    interface (``tool0``, the URDF's joint names and limits).

    Its :meth:`start_configuration` is :func:`inverse_kinematics` from qn with seeded restarts
    (the experiments' start poses have always been those); it has no link geometry, so
    :meth:`collisions` reports none (check self-collisions with ``ArmKinematics``).
    """

    joint_names = P.JOINT_NAMES
    lower = P.Q_LOWER
    upper = P.Q_UPPER

    def _as_q(self, q: ArrayLike, name: str = "q") -> Array:
        arr = _as_q(q, name)
        if arr.shape != (P.N_JOINTS,):
            raise ValueError(f"{name} must have shape ({P.N_JOINTS},), got {arr.shape}")
        return arr

    def fk(self, q: ArrayLike) -> Array:
        return tool_pose(self._as_q(q))

    def jacobian(self, q: ArrayLike) -> Array:
        return jacobian(self._as_q(q))

    def ik(self, position: ArrayLike | None = None, rotation: ArrayLike | None = None,
           q0: ArrayLike | None = None, **options) -> IKResult:
        if position is None:
            raise ValueError("the PUMA's DH IK needs a position target")
        return inverse_kinematics(position, rotation, q0, **options)

    def start_configuration(self, position: ArrayLike, rotation: ArrayLike | None = None) -> IKResult:
        return inverse_kinematics(position, self.tool_down_rotation() if rotation is None else rotation)

    def tool_down_rotation(self) -> Array:
        return np.array(P.TOOL_DOWN)

    def collisions(self, q: ArrayLike, clearance: float) -> list[tuple[str, str]]:
        self._as_q(q)
        return []


def _point_masses(q: Array) -> tuple[Array, Array]:
    """Base-frame centres of mass (..., n, 3) and masses (n,) of links 1..6, sensor body, tool."""
    frames = dh_frames(q)
    coms = [frames[..., i + 1, :, :] @ np.array([*P.LINKS[i].com, 1.0]) for i in range(P.N_JOINTS)]
    f6 = frames[..., -1, :, :]
    coms += [f6 @ np.array([0.0, 0.0, dz, 1.0]) for _, _, dz in P.PAYLOAD]
    masses = np.array([link.mass for link in P.LINKS] + [m for _, m, _ in P.PAYLOAD])
    return np.stack(coms, axis=-2)[..., :3], masses


def gravity_torque(q: ArrayLike, payload: bool = True) -> Array:
    """Joint torques [N m] that hold the arm still against gravity (``-9.81 m/s^2`` along base z).

    ``tau = -sum_k J_com,k^T m_k g``, i.e. the inverse dynamics at zero velocity and acceleration
    (what a controller must supply; the generalised gravity force is its negative).  Sums the six
    links (published masses and COMs, :data:`puma560.LINKS`) and, with ``payload``, the
    force/torque sensor body and the tool (:data:`puma560.PAYLOAD`).  Shape (..., 6).
    """
    qa = _as_q(q)
    frames = dh_frames(qa)
    coms, masses = _point_masses(qa)
    n_bodies = P.N_JOINTS + (len(P.PAYLOAD) if payload else 0)
    coms, masses = coms[..., :n_bodies, :], masses[:n_bodies]
    # body k >= 6 rides on link 6; body k < 6 on link k+1 (joint j moves bodies on links >= j)
    carrier = np.minimum(np.arange(n_bodies), P.N_JOINTS - 1)
    weight = masses[:, None] * P.GRAVITY  # (n, 3)
    tau = np.zeros(qa.shape)
    for j in range(P.N_JOINTS):
        on = carrier >= j
        z, o = frames[..., j, :3, 2], frames[..., j, :3, 3]
        moment = np.sum(np.cross(coms[..., on, :] - o[..., None, :], weight[on]), axis=-2)
        tau[..., j] = -np.sum(z * moment, axis=-1)
    return tau
