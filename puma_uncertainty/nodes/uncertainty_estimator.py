"""``uncertainty_estimator``: estimates sigma_c and sigma_m from commanded lines and measured poses.

Subscribes ``cmd_vel`` (geometry_msgs/TwistStamped: the stamp is when the command takes effect, a
zero stamp means "now" on the node's clock; the linear part is the tool velocity [m/s], base frame;
or ``command_type`` Twist, stamped on receipt) and ``tool_pose`` (geometry_msgs/PoseWithCovarianceStamped,
measured; or by ``pose_type`` PoseStamped, nav_msgs/Odometry, tf2_msgs/TFMessage — the ``frame_id`` ->
``tool_frame`` chain, with ``/tf_static`` composed in — or sensor_msgs/JointState through ``urdf`` to the
``tool_frame`` link: the offline path's inputs, :mod:`puma_uncertainty.estimation.inputs`, where the type
is importable) — names set by the parameters ``command_topic``/``pose_topic`` or by remapping.  Feeds an
:class:`~puma_uncertainty.estimation.estimator.UncertaintyEstimator` and publishes each successful fit on
``uncertainty/estimate`` (diagnostic_msgs/DiagnosticArray, LATCHED).  Services ``~/fit`` (fit now)
and ``~/reset`` (forget every sample and the estimate), both std_srvs/Trigger with a one-line summary.
``~/status`` (DiagnosticArray, LATCHED, every ``STATUS_PERIOD`` s when they changed): the samples
held, keys ``n_commands``, ``n_poses``, ``n_invalid`` — a client that needs the node to see its
first commands waits for ``n_poses`` to leave zero (the pose stream is matched) before moving.

Sigma convention: ``sigma_c`` [m] sensor standard deviation per axis (quantization included),
``sigma_m`` [m^(1/2)] control noise, variance ``sigma_m^2 s`` after path length ``s`` (eq. 4:
``var = sigma_c^2 + sigma_m^2 s``).

The estimate: one DiagnosticStatus (name ``uncertainty_estimator: control uncertainty``, level OK,
or WARN when the chi-square test rejects the model) whose ``values`` are these keys (numbers as
Python ``repr`` of floats, SI units):

* ``sigma_c``, ``sigma_m`` — the maximum-likelihood estimates; ``method`` = ``ml``;
  ``interval_level`` (0.95 by default);
* ``ml.sigma_c``, ``ml.sigma_m``, ``ml.sigma_c.low``, ``ml.sigma_c.high``, ``ml.sigma_m.low``,
  ``ml.sigma_m.high`` — with profile-likelihood (or Fisher) intervals, ``ml.interval_method``;
* ``ls.*`` — the same six for the paper's plain least squares on the per-distance variances;
* ``wls.*`` — the same six for weighted least squares;
* ``n_runs``, ``n_rejected_runs``, ``n_crossings``, ``n_commands``, ``n_poses``, ``n_invalid`` —
  sample counts;
* ``confidence`` (0.9), ``model_accepted`` (``true``/``false``/``untested``),
  ``n_distances_accepted``, ``n_distances_tested``;
* per circle ``k`` = 1, 2, ...: ``distance.k.radius`` [m], ``distance.k.count``, ``distance.k.mean``,
  ``distance.k.variance`` [m^2] (sample), ``distance.k.predicted_variance`` [m^2] (eq. 4, ML),
  ``distance.k.chi2``, ``distance.k.dof``, ``distance.k.p``, ``distance.k.confidence`` (Fig. 5's
  ordinate, 1 - p) and ``distance.k.verdict`` (``accept``/``reject``/``untested``).

:func:`~puma_uncertainty.ros.estimate_message.estimate_key_values` builds them and
:func:`~puma_uncertainty.ros.estimate_message.parse_estimate` reads them back.

Bad input — NaN/inf poses or commands, a ``frame_id`` other than the ``frame_id`` parameter (empty
counts as it), runs too short for the first circle, no messages, too few samples — gives a throttled warning with the reason (and, for ``~/fit``, ``success = false`` and the
reason); the node keeps running and keeps publishing its previous estimate.

Samples survive a restart: with ``state_file`` set they are saved there (atomically, ``.npz``) every
``state_save_period`` s when new ones came, after each fit and on shutdown, and reloaded (and
fitted) on start.  ``~/reset`` empties the file too.
"""
from __future__ import annotations

import sys
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_srvs.srv import Trigger

from puma_uncertainty.bag.reader import message_class
from puma_uncertainty.estimation.estimator import EstimationError, Estimate, EstimatorConfig, UncertaintyEstimator
from puma_uncertainty.estimation.settings import SETTINGS, estimator_config
from puma_uncertainty.estimation.inputs import (COMMAND_TYPES, DERIVED_POSE_TYPES, POSE_COV, POSE_TYPES, TF,
                                                TF_STATIC_TOPIC, TWIST_STAMPED, PoseReader, command_numbers,
                                                frame_of)
from puma_uncertainty.ros.draining import create_draining_subscription
from puma_uncertainty.ros.estimate_message import STATUS_NAME, estimate_key_values
from puma_uncertainty.ros.node_main import run_node
from puma_uncertainty.ros.parameters import Param, ParameterTable
from puma_uncertainty.ros.qos import COMMANDS, LATCHED, SENSOR_STREAM
from puma_uncertainty.ros.status import CountsStatus

# SENSOR_STREAM (reliable, volatile) with a deep reader queue: a fit holds the executor for a moment
# and a fast simulation bursts; every pose counts for the runs.
POSE_QOS = QoSProfile(depth=10_000, history=SENSOR_STREAM.history, reliability=SENSOR_STREAM.reliability,
                      durability=SENSOR_STREAM.durability)

WARN_PERIOD = 5.0  # s between repeated warnings of one kind
STATUS_PERIOD = 0.25  # s between checks of the sample counts for ~/status

PARAMS = [
    Param("command_topic", "cmd_vel", "commanded tool velocity topic (of command_type)", read_only=True),
    Param("pose_topic", "tool_pose", "measured tool pose topic (of pose_type)", read_only=True),
    Param("frame_id", "base_link", "frame of the commands and poses; others are ignored (empty: this one)",
          read_only=True),
    Param("auto_fit_period", 0.0, "fit and publish every this many wall-clock seconds; 0 = only on ~/fit",
          low=0.0, high=3600.0),
    Param("state_file", "", "file keeping the samples across restarts (.npz); empty = none", read_only=True),
    Param("state_save_period", 10.0, "save the samples this often (wall clock) when new ones came [s]",
          low=0.1, high=3600.0),
    Param("command_type", TWIST_STAMPED, "type of the command topic", choices=COMMAND_TYPES, read_only=True),
    Param("pose_type", POSE_COV, "type of the pose topic (TFMessage: the frame_id -> tool_frame chain of /tf)",
          choices=POSE_TYPES + DERIVED_POSE_TYPES, read_only=True),
    Param("tool_frame", "tool0", "tool frame in /tf, or tool link of urdf for JointState", read_only=True),
    Param("urdf", "", "URDF path or known arm name, for JointState poses", read_only=True),
    *SETTINGS,
]


class UncertaintyEstimatorNode(Node):
    """The node (module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("uncertainty_estimator", **kwargs)
        self.params = ParameterTable(self, PARAMS, on_change=self._on_change)
        self.estimator = UncertaintyEstimator(self._config())
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._dirty = False
        self._closed = False
        self.publisher = self.create_publisher(DiagnosticArray, "uncertainty/estimate", LATCHED)
        p = self.params
        # the offline path's readers; a type not importable here fails the start with its name
        self.poses = PoseReader(p["pose_type"], p["frame_id"], p["tool_frame"], p["urdf"])
        # fast streams arrive in bursts: taken in one callback each (ros.draining)
        create_draining_subscription(self, message_class(p["command_type"]), p["command_topic"], self._on_command,
                                     COMMANDS)
        create_draining_subscription(self, message_class(p["pose_type"]), p["pose_topic"], self._on_pose, POSE_QOS)
        if p["pose_type"] == TF:
            self.create_subscription(message_class(TF), TF_STATIC_TOPIC, self.poses.add_static, LATCHED)
        self.create_service(Trigger, "~/fit", self._on_fit)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.status = CountsStatus(self, f"{self.get_fully_qualified_name()}: samples")
        self.create_timer(STATUS_PERIOD, self._publish_status, clock=self._steady)
        self._fit_timer = None
        self._arm_fit_timer()
        self._state_file = Path(self.params["state_file"]).expanduser() if self.params["state_file"] else None
        self._save_timer = None
        if self._state_file is not None:
            self._load_state()
            self._save_timer = self.create_timer(self.params["state_save_period"], self._save_if_dirty,
                                                 clock=self._steady)

    # ------------------------------------------------------------------ parameters
    def _config(self) -> EstimatorConfig:
        return estimator_config(self.params.values)

    def _on_change(self, name: str, value) -> None:
        if name == "auto_fit_period":
            self._arm_fit_timer()
        elif name == "state_save_period" and self._save_timer is not None:
            self._save_timer.cancel()
            self.destroy_timer(self._save_timer)
            self._save_timer = self.create_timer(value, self._save_if_dirty, clock=self._steady)
        else:
            self.estimator.config = self._config()

    def _publish_status(self) -> None:
        """The sample counts on ~/status, when they changed."""
        e = self.estimator
        self.status.publish({"n_commands": e.n_commands, "n_poses": e.n_poses, "n_invalid": e.n_invalid},
                            f"{e.n_commands} commands, {e.n_poses} poses, {e.n_invalid} invalid")

    def _arm_fit_timer(self) -> None:
        if self._fit_timer is not None:
            self._fit_timer.cancel()
            self.destroy_timer(self._fit_timer)
            self._fit_timer = None
        period = self.params["auto_fit_period"]
        if period > 0:
            self._fit_timer = self.create_timer(period, self._auto_fit, clock=self._steady)

    # ------------------------------------------------------------------ input
    def _warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=WARN_PERIOD)

    def _frame_ok(self, msg, what: str) -> bool:
        frame = frame_of(msg)
        if frame in ("", self.params["frame_id"].lstrip("/")) or (what == "pose" and self.poses.derived):
            return True
        self._warn(f"ignored a {what}: frame_id {frame!r}, expected {self.params['frame_id']!r}")
        return False

    def _on_command(self, msg) -> None:
        if not self._frame_ok(msg, "command"):
            return
        t, v = command_numbers(msg, self.get_clock().now().nanoseconds)
        try:
            self.estimator.add_command(t, v)
            self._dirty = True
        except ValueError as error:
            self._warn(f"ignored a command: {error}")

    def _on_pose(self, msg) -> None:
        if not self._frame_ok(msg, "pose"):
            return
        try:
            for t, p in self.poses.rows(msg, self.get_clock().now().nanoseconds):
                self.estimator.add_pose(t, p)
                self._dirty = True
        except ValueError as error:
            self._warn(f"ignored a pose: {error}")

    # ------------------------------------------------------------------ fitting
    def fit_and_publish(self) -> tuple[bool, str]:
        """Fit; publish on success.  (success, summary or reason)."""
        try:
            estimate = self.estimator.fit()
        except EstimationError as error:
            kept = " (previous estimate kept)" if self.estimator.estimate is not None else ""
            return False, f"no fit: {error}{kept}"
        self.publish(estimate)
        return True, estimate.summary()

    def publish(self, estimate: Estimate) -> None:
        level = DiagnosticStatus.WARN if estimate.model_accepted is False else DiagnosticStatus.OK
        status = DiagnosticStatus(level=level, name=STATUS_NAME, message=estimate.summary(), hardware_id="puma560",
                                  values=[KeyValue(key=k, value=v) for k, v in estimate_key_values(estimate)])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.publisher.publish(msg)

    def _auto_fit(self) -> None:
        ok, text = self.fit_and_publish()
        if not ok:
            self._warn(text)
        self._save_if_dirty()

    def _on_fit(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.fit_and_publish()
        if not response.success:
            self._warn(response.message)
        self._save_if_dirty()
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        n_c, n_p = self.estimator.n_commands, self.estimator.n_poses
        self.estimator.reset()
        self._dirty = True
        self._save_if_dirty()
        response.success = True
        response.message = f"forgot {n_c} commands, {n_p} poses and the estimate"
        return response

    # ------------------------------------------------------------------ persistence
    def _load_state(self) -> None:
        assert self._state_file is not None
        if not self._state_file.exists():
            self.get_logger().info(f"state file {self._state_file} not there yet: starting empty")
            return
        try:
            self.estimator.load_state(self._state_file)
        except (ValueError, FileNotFoundError) as error:
            self.get_logger().warning(f"starting empty: {error}")
            return
        self.get_logger().info(f"reloaded {self.estimator.n_commands} commands and {self.estimator.n_poses} poses "
                               f"from {self._state_file}")
        ok, text = self.fit_and_publish()
        (self.get_logger().info if ok else self.get_logger().warning)(text)

    def _save_if_dirty(self) -> None:
        if self._state_file is None or not self._dirty:
            return
        try:
            self.estimator.save_state(self._state_file)
            self._dirty = False
        except OSError as error:
            self._warn(f"cannot save the samples to {self._state_file}: {error}")

    def close(self) -> None:
        """Save the samples (called by run_node at shutdown; idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._save_if_dirty()
        self.poses.close()


def main(args: list[str] | None = None) -> int:
    return run_node(UncertaintyEstimatorNode, args)


if __name__ == "__main__":
    sys.exit(main())
