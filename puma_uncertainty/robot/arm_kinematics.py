"""Kinematics of any :class:`~puma_uncertainty.robot.arm_spec.ArmSpec` from its URDF (ROS-free).

:func:`kinematics_for` picks the back end of an arm.  :class:`ArmKinematics` loads the arm into a
private pybullet ``DIRECT`` client (its own physics server, never the simulation's) and gives
forward kinematics, the geometric Jacobian and a damped-least-squares IK with joint limits, so the
experiment protocols can compute start configurations for any arm.  :func:`find_start_positions`
and :func:`check_lines` compute and verify the control-uncertainty experiment's three start
positions (:func:`check_lines` on either back end).

Conventions as :mod:`puma_uncertainty.robot.kinematics`: SI units, the base link frame is the
world frame (the arm is loaded at the origin), joint vectors in :attr:`ArmSpec.joint_names`
order, Jacobians ``[v; omega]`` (6 x n) of a link frame's origin in the base frame.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from puma_uncertainty.robot import kinematics as K
from puma_uncertainty.robot import puma560 as P
from puma_uncertainty.robot.arm_spec import ArmSpec
from puma_uncertainty.robot.ik import ChainKinematics, IKResult, solve_ik

Array = NDArray[np.float64]

DOWN = np.array([0.0, 0.0, -1.0])
LINE_LENGTH = 0.14
"""Length [m] of the experiment's straight lines (the paper's 5 in = 0.127 m, plus margin)."""
DIRECTIONS = 16
"""Directions of the lines, pi/8 apart (the paper's 16)."""
MIN_SIGMA = 0.02
"""Smallest singular value of the 6 x n tool Jacobian a start or line point may have: keeps the
experiment away from the stretched-arm and wrist singularities, where resolved-rate control
degrades (units mix m/rad and rad/rad: a conditioning floor, not a physical quantity)."""
CLEARANCE = 0.005
"""Minimum distance [m] between links that do not touch at home (self-collision check)."""


def _rotation_error(r_target: Array, r_current: Array) -> Array:
    """Rotation vector of ``R_target R_current^T`` [rad] (:func:`kinematics.orientation_error`,
    written out: scipy's Rotation costs more than the rest of an IK iteration)."""
    m = r_target @ r_current.T
    w = 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    s = float(np.linalg.norm(w))
    angle = math.atan2(s, (np.trace(m) - 1.0) / 2.0)
    if angle > math.pi - 1e-3:  # near a half turn the skew part loses the axis
        return K.orientation_error(r_target, r_current)
    return w if s < 1e-15 else w * (angle / s)


def _axis_error(z_target: Array, z_current: Array) -> Array:
    """Rotation vector turning ``z_current`` onto ``z_target`` (the shortest way)."""
    cross = np.cross(z_current, z_target)
    s, c = float(np.linalg.norm(cross)), float(np.dot(z_current, z_target))
    angle = math.atan2(s, c)
    if s < 1e-12:
        if c > 0:
            return np.zeros(3)
        perp = np.cross(z_current, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(z_current, [0.0, 1.0, 0.0])
        return perp / np.linalg.norm(perp) * angle
    return cross / s * angle


class ArmKinematics(ChainKinematics):
    """FK, Jacobian and IK of ``spec``'s base -> tool chain in a private pybullet DIRECT client.

    Use as a context manager or call :meth:`close` (the client is freed either way at exit).
    """

    def __init__(self, spec: ArmSpec):
        # pybullet prints its build time on stdout when imported: only an arm's kinematics loads it
        import pybullet as pb
        from pybullet_utils.bullet_client import BulletClient

        self.spec = spec
        self._pb = BulletClient(pb.DIRECT)
        self._cid = self._pb._client   # BulletClient's id of its server
        # The IK iterations' calls, bound once (a BulletClient attribute lookup per call costs more).
        self._reset_joint_state = self._pb.resetJointState
        self._get_link_state = self._pb.getLinkState
        self._calculate_jacobian = self._pb.calculateJacobian
        self._matrix_from_quaternion = pb.getMatrixFromQuaternion   # arithmetic: no server
        try:
            self._body = self._pb.loadURDF(str(spec.urdf), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE)
            self._index_links_and_joints()
        except Exception:
            self.close()
            raise
        self.joint_names = spec.joint_names
        self.lower = spec.lower_array
        self.upper = spec.upper_array
        # Restarts sample finite ranges: a continuous joint's [-pi, pi] covers every angle.
        self._sample_lo = np.where(np.isfinite(self.lower), self.lower, -math.pi)
        self._sample_hi = np.where(np.isfinite(self.upper), self.upper, math.pi)
        self._pairs: list[tuple[int, int]] | None = None

    # --- set-up ----------------------------------------------------------------------------------
    def _index_links_and_joints(self) -> None:
        pb, body = self._pb, self._body
        base = pb.getBodyInfo(body)[0].decode()
        if base != self.spec.base_link:
            raise ValueError(f"pybullet's base of {self.spec.urdf} is {base!r}, "
                             f"not base_link {self.spec.base_link!r}")
        self.link_index: dict[str, int] = {base: -1}
        joint_index: dict[str, int] = {}
        self._parent: dict[int, int] = {}
        dofs: list[int] = []
        for j in range(pb.getNumJoints(body)):
            info = pb.getJointInfo(body, j)
            joint_index[info[1].decode()] = j
            self.link_index[info[12].decode()] = j
            self._parent[j] = info[16]
            if info[2] != pb.JOINT_FIXED:
                dofs.append(j)
        missing = [n for n in self.spec.joint_names if n not in joint_index]
        if missing:
            raise ValueError(f"joints {missing} of the spec not found in {self.spec.urdf}")
        self.joint_index = tuple(joint_index[n] for n in self.spec.joint_names)
        if sorted(dofs) != sorted(self.joint_index):
            raise ValueError(f"movable joints of {self.spec.urdf} ({dofs}) differ from the chain "
                             f"{self.spec.joint_names}")
        self._dofs = dofs  # pybullet's order of the Jacobian columns
        self._column = [dofs.index(j) for j in self.joint_index]
        self.tool_index = self.link_index[self.spec.tool_link]

    def close(self) -> None:
        if getattr(self, "_cid", None) is not None:
            try:
                self._pb.disconnect()
            except Exception:  # already gone (interpreter shutdown)
                pass
            self._cid = None

    def __del__(self) -> None:
        self.close()

    def _as_q(self, q: ArrayLike, name: str = "q") -> Array:
        try:
            arr = np.asarray(q, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be {self.n} numbers, got {q!r}") from exc
        if arr.shape != (self.n,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be {self.n} finite numbers for {self.spec.joint_names}, got {q!r}")
        return arr

    def _link(self, link: str | None) -> int:
        if link is None:
            return self.tool_index
        if link not in self.link_index:
            raise ValueError(f"link {link!r} not in {self.spec.name}; links: {sorted(self.link_index)}")
        return self.link_index[link]

    def _set(self, q: Array) -> None:
        for j, v in zip(self.joint_index, q):
            self._reset_joint_state(self._body, j, float(v))

    # --- kinematics ------------------------------------------------------------------------------
    def fk(self, q: ArrayLike, link: str | None = None) -> Array:
        """Pose (4x4) of ``link`` (default the tool link) in the base frame."""
        qa = self._as_q(q)
        idx = self._link(link)
        if idx < 0:
            return np.eye(4)
        self._set(qa)
        return self._pose(idx)

    def _pose(self, idx: int) -> Array:
        st = self._get_link_state(self._body, idx, computeForwardKinematics=True)
        t = np.eye(4)
        t[:3, :3] = np.array(self._matrix_from_quaternion(st[5])).reshape(3, 3)
        t[:3, 3] = st[4]
        return t

    def jacobian(self, q: ArrayLike, link: str | None = None) -> Array:
        """Geometric Jacobian (6 x n, rows ``[v; omega]``) of ``link``'s frame origin, base frame."""
        qa = self._as_q(q)
        idx = self._link(link)
        if idx < 0:
            return np.zeros((6, self.n))
        self._set(qa)
        return self._jacobian(qa, idx)

    def _jacobian(self, qa: Array, idx: int) -> Array:
        pos = [0.0] * len(self._dofs)
        for c, v in zip(self._column, qa):
            pos[c] = float(v)
        zero = [0.0] * len(self._dofs)
        # localPosition is relative to the link frame (checked against the PUMA's DH Jacobian,
        # test_robot_arms.py), not to the centre of mass as pybullet's guide says.
        lin, ang = self._calculate_jacobian(self._body, idx, [0.0, 0.0, 0.0], pos, zero, zero)
        jac = np.vstack([np.array(lin), np.array(ang)])
        return jac[:, self._column]

    def tool_down_rotation(self) -> Array:
        """Tool orientation at the spec's home: :attr:`ArmSpec.tool_down` if set (checked against
        the forward kinematics), else the forward kinematics'; its z axis must point down."""
        r = self.fk(self.spec.home_array)[:3, :3]
        if float(np.dot(r[:, 2], DOWN)) < 1.0 - 1e-9:
            raise ValueError(f"home {self.spec.home} of {self.spec.name} does not point the tool "
                             f"down: tool z = {r[:, 2]}")
        if self.spec.tool_down:
            exact = self.spec.tool_down_rotation
            if np.max(np.abs(exact - r)) > 1e-6:
                raise ValueError(f"tool_down of {self.spec.name} is {exact.tolist()}, but the tool "
                                 f"has {r.round(6).tolist()} at home")
            return exact
        return r

    # --- IK --------------------------------------------------------------------------------------
    def ik(
        self,
        position: ArrayLike | None = None,
        rotation: ArrayLike | None = None,
        q0: ArrayLike | None = None,
        *,
        z_axis: ArrayLike | None = None,
        tol: float = 1e-7,
        rot_tol: float = 1e-7,
        max_iterations: int = 200,
        restarts: int = 8,
        seed: int = 0,
        max_step: float = 0.3,
    ) -> IKResult:
        """Damped-least-squares IK of the tool link with joint limits.

        Targets: ``position`` [m] and either a full ``rotation`` (3x3) or just the tool's
        ``z_axis`` direction (yaw free).  :func:`~puma_uncertainty.robot.ik.solve_ik` with steps
        as :func:`kinematics.dls_step`; a stalled start restarts from seeded random
        configurations.  ``q0`` defaults to the spec's home.
        """
        p_t = None if position is None else K._as_vector(position, 3, "position")
        if rotation is not None and z_axis is not None:
            raise ValueError("give rotation or z_axis, not both")
        r_t = None if rotation is None else K._check_rotation(rotation, "rotation")
        z_t = None
        if z_axis is not None:
            z_t = K._as_vector(z_axis, 3, "z_axis")
            if np.linalg.norm(z_t) < 1e-9:
                raise ValueError(f"z_axis must be a nonzero vector, got {z_axis!r}")
            z_t = z_t / np.linalg.norm(z_t)
        if p_t is None and r_t is None and z_t is None:
            raise ValueError("ik needs a position, a rotation or a z_axis target")
        start = self.spec.home_array if q0 is None else self._as_q(q0, "q0")
        rows = ([0, 1, 2] if p_t is not None else []) + ([3, 4, 5] if r_t is not None or z_t is not None else [])

        def residual(q: Array) -> tuple[Array, float, float]:
            self._set(q)
            pose = self._pose(self.tool_index)
            parts = []
            pos_err = rot_err = 0.0
            if p_t is not None:
                e_p = p_t - pose[:3, 3]
                pos_err = float(np.linalg.norm(e_p))
                parts.append(e_p)
            if r_t is not None or z_t is not None:
                e_r = _rotation_error(r_t, pose[:3, :3]) if r_t is not None else _axis_error(z_t, pose[:3, 2])
                rot_err = float(np.linalg.norm(e_r))
                parts.append(e_r)
            return np.concatenate(parts), pos_err, rot_err

        return solve_ik(residual, lambda q: self._jacobian(q, self.tool_index)[rows], _dls, start, self.lower,
                        self.upper, (self._sample_lo, self._sample_hi), tol=tol, rot_tol=rot_tol,
                        max_iterations=max_iterations, restarts=restarts, seed=seed, max_step=max_step)

    def start_configuration(self, position: ArrayLike, rotation: ArrayLike | None = None,
                            step: float = 0.02) -> IKResult:
        """Joint angles putting the tool at ``position`` with ``rotation`` (default: tool down as
        at home), reached by continuation along the straight line from the home tool tip, so the
        solution is on home's branch (elbow, wrist) and is the same every time."""
        p = K._as_vector(position, 3, "position")
        r = self.tool_down_rotation() if rotation is None else rotation
        home = self.spec.home_array
        p0 = self.fk(home)[:3, 3]
        n = max(1, int(math.ceil(np.linalg.norm(p - p0) / step)))
        path = p0 + np.outer(np.arange(1, n + 1) / n, p - p0)
        return self.ik_path(path, r, home)[-1]

    # --- conditioning and self-collision ----------------------------------------------------------
    def collisions(self, q: ArrayLike, clearance: float = CLEARANCE) -> list[tuple[str, str]]:
        """Pairs of links closer than ``clearance`` [m], ignoring parent/child pairs and pairs
        that are that close at home already (mesh neighbours: they touch by design)."""
        body, detect, closest = self._body, self._pb.performCollisionDetection, self._pb.getClosestPoints
        names = {v: k for k, v in self.link_index.items()}
        if self._pairs is None:
            self._set(self.spec.home_array)
            detect()
            pairs = []
            for a, b in itertools.combinations(sorted(names), 2):
                if self._parent.get(b) == a or self._parent.get(a) == b:
                    continue
                if closest(body, body, clearance, a, b):
                    continue
                pairs.append((a, b))
            self._pairs = pairs
        self._set(self._as_q(q))
        detect()
        return [(names[a], names[b]) for a, b in self._pairs if closest(body, body, clearance, a, b)]


def kinematics_for(arm: ArmSpec | None) -> ChainKinematics:
    """The kinematics of ``arm``: the PUMA-560's DH model (:class:`kinematics.PumaKinematics`) for
    None or the catalogued PUMA at its own home, else :class:`ArmKinematics` of its URDF.  Callers
    use the :class:`~puma_uncertainty.robot.ik.ChainKinematics` interface either way."""
    if arm is None or (arm.catalogued and arm.name == "puma560" and arm.home == P.HOME):
        return K.PumaKinematics()
    return ArmKinematics(arm)


def _dls(jac: Array, e: Array) -> Array:
    """Damped-least-squares step; manipulability-damped as the PUMA's when m <= n."""
    m, n = jac.shape
    if m <= n:
        return K.dls_step(jac, e)
    lam2 = 1e-6
    return np.linalg.solve(jac.T @ jac + lam2 * np.eye(n), jac.T @ e)


# --- The control-uncertainty experiment's start positions -----------------------------------------

@dataclass(frozen=True)
class LineCheck:
    """Outcome of :func:`check_lines`."""

    ok: bool
    worst_position_error: float
    """[m], over all line points"""
    worst_rotation_error: float
    """[rad]"""
    min_sigma: float
    """smallest :meth:`ArmKinematics.sigma_min` met"""
    failures: tuple[str, ...]
    """why points failed (empty if ok)"""


def _point_ok(kin: ChainKinematics, res: IKResult, tol: float, min_sigma: float,
              clearance: float | None) -> tuple[bool, float, str]:
    if not (res.success and res.position_error <= tol):
        return False, math.nan, f"IK error {res.position_error:.2e} m"
    if not kin.within_limits(res.q):
        return False, math.nan, "outside the joint limits"
    sigma = kin.sigma_min(res.q) if kin.n >= 6 else math.inf
    if sigma < min_sigma:
        return False, sigma, f"sigma_min {sigma:.4f} < {min_sigma}"
    if clearance is not None:
        hits = kin.collisions(res.q, clearance)
        if hits:
            return False, sigma, f"self-collision {hits[0]}"
    return True, sigma, ""


def check_lines(
    kin: ChainKinematics,
    start: ArrayLike,
    rotation: ArrayLike | None = None,
    *,
    length: float = LINE_LENGTH,
    directions: int = DIRECTIONS,
    samples: int = 7,
    tol: float = 1e-6,
    min_sigma: float = MIN_SIGMA,
    clearance: float | None = CLEARANCE,
) -> LineCheck:
    """Are the straight horizontal lines of ``length`` [m] in ``directions`` directions from
    ``start`` reachable with the tool held at ``rotation`` (default: tool down as at home)?

    ``kin`` is either back end.  Each line is followed by IK continuation from the start
    configuration (``kin.start_configuration``) at ``samples`` points; each point needs an IK
    error below ``tol`` [m] and ``tol`` [rad], joints within limits, a tool Jacobian with
    smallest singular value >= ``min_sigma`` and (unless ``clearance`` is None) no
    self-collision (none on the DH back end, which has no link geometry).
    """
    r = kin.tool_down_rotation() if rotation is None else np.asarray(rotation, dtype=float)
    p0 = K._as_vector(start, 3, "start")
    failures: list[str] = []
    worst_p = worst_r = 0.0
    min_s = math.inf
    res0 = kin.start_configuration(p0, r)
    ok0, s0, why = _point_ok(kin, res0, tol, min_sigma, clearance)
    if not ok0:
        return LineCheck(False, res0.position_error, res0.orientation_error, s0, (f"start: {why}",))
    min_s = s0
    for k in range(directions):
        th = 2.0 * math.pi * k / directions
        d = np.array([math.cos(th), math.sin(th), 0.0])
        pts = p0 + np.outer(np.arange(1, samples + 1) / samples * length, d)
        results = kin.ik_path(pts, r, res0.q, tol=min(tol, 1e-7), rot_tol=min(tol, 1e-7))
        if len(results) < samples:
            failures.append(f"direction {k}: IK failed at point {len(results)}")
        for i, res in enumerate(results):
            worst_p = max(worst_p, res.position_error)
            worst_r = max(worst_r, res.orientation_error)
            # collisions are checked at the line's ends only: they are slow, and links move little
            ok, s, why = _point_ok(kin, res, tol, min_sigma,
                                   clearance if i == len(results) - 1 else None)
            if not math.isnan(s):
                min_s = min(min_s, s)
            if not ok:
                failures.append(f"direction {k} at {(i + 1) * length / samples:.3f} m: {why}")
                break
    return LineCheck(not failures, worst_p, worst_r, min_s, tuple(failures))


def find_start_positions(
    kin: ArmKinematics,
    *,
    length: float = LINE_LENGTH,
    directions: int = DIRECTIONS,
    margin: float = 0.02,
    step: float = 0.01,
    min_sigma: float = MIN_SIGMA,
    clearance: float | None = CLEARANCE,
) -> tuple[tuple[float, float, float], ...]:
    """Three start positions (inner, middle, outer) for the control-uncertainty experiment.

    On the horizontal plane of the home tool tip, along the ray from the base z axis through it,
    the radial interval where the tool reaches with the home (tool-down) orientation is scanned
    in ``step`` [m]; the inner and outer starts sit ``length + margin`` inside its ends (and move
    further in until :func:`check_lines` passes), the middle one halfway.  Rounded to 1 mm.
    """
    r = kin.tool_down_rotation()
    p_home = kin.fk(kin.spec.home_array)[:3, 3]
    rho_home = float(np.hypot(p_home[0], p_home[1]))
    phi = math.atan2(p_home[1], p_home[0]) if rho_home > 1e-6 else 0.0
    u = np.array([math.cos(phi), math.sin(phi), 0.0])
    z = float(p_home[2])

    def at(rho: float) -> np.ndarray:
        return np.array([rho * u[0], rho * u[1], z])

    def reach(sign: float) -> float:
        """Last feasible radius scanning from home outward (+1) or inward (-1)."""
        q = kin.spec.home_array
        rho = rho_home
        while True:
            nxt = rho + sign * step
            if nxt <= 0.0:
                return rho
            res = kin.ik(at(nxt), r, q, restarts=0)
            if not _point_ok(kin, res, 1e-6, min_sigma, clearance)[0]:
                return rho
            rho, q = nxt, res.q

    rho_in, rho_out = reach(-1.0), reach(+1.0)
    lo, hi = rho_in + length + margin, rho_out - length - margin
    if lo > hi:
        raise ValueError(f"{kin.spec.name}: no room for {length} m lines at height {z:.3f} m "
                         f"(reachable radii {rho_in:.3f}..{rho_out:.3f} m along azimuth {phi:.3f})")

    def verified(rho: float, toward: float) -> float:
        while lo - 1e-9 <= rho <= hi + 1e-9 or toward == 0.0:
            p = np.round(at(rho), 3)
            if check_lines(kin, p, r, length=length, directions=directions, min_sigma=min_sigma,
                           clearance=clearance).ok:
                return rho
            if toward == 0.0:
                break
            rho += toward * step
        raise ValueError(f"{kin.spec.name}: no start position passes the line check between "
                         f"radii {lo:.3f} and {hi:.3f} m at height {z:.3f} m")

    inner = verified(lo, +1.0)
    outer = verified(hi, -1.0)
    middle = verified(0.5 * (inner + outer), +1.0)
    return tuple(tuple(float(v) for v in np.round(at(rho), 3)) for rho in (inner, middle, outer))  # type: ignore[return-value]


def tool_down_home(kin: ArmKinematics, tries: int = 24, seed: int = 0) -> Array:
    """A tool-down configuration for an arm without a known home: orientation-only IK (tool z
    down, yaw and position free) from the spec's configuration and seeded random ones; of the
    solutions with the tool tip above the mounting surface and no self-collision, the best
    conditioned (largest :meth:`ArmKinematics.sigma_min`)."""
    rng = np.random.default_rng(seed)
    best: tuple[float, Array] | None = None
    for k in range(tries):
        q0 = kin.spec.home_array if k == 0 else rng.uniform(kin._sample_lo, kin._sample_hi)
        res = kin.ik(None, q0=q0, z_axis=DOWN, rot_tol=1e-9, restarts=0)
        if not res.success or kin.fk(res.q)[2, 3] <= 0.05 or kin.collisions(res.q):
            continue
        sigma = kin.sigma_min(res.q) if kin.n >= 6 else 1.0
        if best is None or sigma > best[0]:
            best = (sigma, res.q)
    if best is None:
        raise ValueError(f"{kin.spec.name}: found no configuration pointing the tool down with "
                         f"the tool tip above the base; pass home=...")
    return best[1]


def complete_spec(spec: ArmSpec, compute_home: bool = True) -> ArmSpec:
    """``spec`` with a computed tool-down home (if ``compute_home``, :func:`tool_down_home`) and
    the start positions (:func:`find_start_positions`)."""
    with ArmKinematics(spec) as kin:
        if compute_home:
            spec = dataclasses.replace(spec, home=tuple(float(v) for v in tool_down_home(kin)))
            kin.spec = spec
            kin._pairs = None  # the "touching at home" pairs belong to the new home
        # Orthonormalised: pybullet's orientations carry ~1e-8 of single-precision residue.
        r = Rotation.from_matrix(kin.fk(spec.home_array)[:3, :3]).as_matrix()
        spec = dataclasses.replace(spec, tool_down=tuple(tuple(float(v) for v in row) for row in r))
        kin.spec = spec
        starts = find_start_positions(kin)
    return dataclasses.replace(spec, start_positions=starts)
