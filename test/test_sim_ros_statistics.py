"""puma_sim over ROS: straight lines commanded over cmd_vel only.

* control (eq. 1): the ground truth's displacement from the ideal line, where the path crosses
  the distances s from its start (as the paper measured along circles), has variance sigma_m^2 s
  per perpendicular axis, chi-square bounds over 230 runs;
* noise off: the tool follows the line within 1 mm;
* sensor: measured minus true tool pose has mean 0 and the configured covariance.

The client must receive every sample (a reliable stream), so the lines are run paced: see
:func:`run_paced`.
"""
import math

import numpy as np
import pytest
from scipy import stats

from ros_helpers import by_stamp, wait_until

from puma_uncertainty.ros.conversions import to_seconds

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

SPEED = 0.2          # [m/s]
MOVE = 0.45          # [s] each cmd_vel's duration (its timeout)
PERIOD = 0.55        # [s] between the starts of two lines (at rest in between)
LENGTHS = (0.01, 0.02, 0.04, 0.08)   # [m]
# [s, sim time] the most the client may lag the simulation before it is paused: 1,000 messages a
# topic at publish_rate 100 Hz, a fifth of SENSOR_STREAM's keep-last history (5,000).
BACKLOG = 10.0


def directions(n):
    """Back and forth along 16 directions, so that the arm stays near home."""
    for k in range(n):
        th = 2 * math.pi * (k // 2 % 16) / 16 + (math.pi if k % 2 else 0.0)
        yield np.array([math.cos(th), math.sin(th), 0.0])


def run_lines(h, n):
    """Command n lines as future-stamped cmd_vel (sent while paused), return their start times and directions."""
    t0 = round(h.sim_time, 3) + 0.1
    plan = [(round(t0 + k * PERIOD, 6), u) for k, u in enumerate(directions(n))]
    for t, u in plan:
        h.send_velocity(SPEED * u, stamp=t)
    h.wait_for(lambda: h.node.sim.pending_commands >= n or h.node.sim.time > t0, 20.0)
    # the first line's samples reach only the readers puma_sim's writers have matched by then
    h.wait_for(lambda: all(sub.get_publisher_count() > 0 for sub in h.client.subscriptions), 10.0)
    run_paced(h, plan[-1][0] + PERIOD)
    return plan


def run_paced(h, end, timeout=300.0):
    """Run the simulation to ``end`` [s], paused whenever this test's client lags it by BACKLOG.

    The client's executor shares the interpreter (its GIL) with the simulation thread, which runs
    flat out when it cannot keep its real_time_factor: the client then falls behind by a backlog
    that grows with the run, and once it exceeds the keep-last history of the stream (5,000) the
    oldest unread samples are dropped, reliable or not (on a fresh 2-core machine 206 of 230 lines
    lost samples). Pausing, in simulation time, changes no sample.
    """
    def lag():
        with h.lock:
            latest = [m[-1].header.stamp for m in h.messages.values() if m]
        return h.sim_time - min((to_seconds(s) for s in latest), default=h.sim_time)

    def at_end() -> bool:
        if lag() > BACKLOG:  # the client catches up, paused
            h.pause(True)
            h.wait_sim(h.sim_time, timeout=120.0)
            h.pause(False)
        return h.sim_time >= end

    h.pause(False)
    wait_until(at_end, timeout, f"the simulation at {end} s")
    h.pause(True)
    h.wait_sim(end, timeout=120.0)


def crossings(truth, plan):
    """Per line: perpendicular displacement (in-plane, z) [m] where the along-line distance reaches each s."""
    out = []
    stamps = sorted(truth)
    for t, u in plan:
        start = truth[round(t, 6)]
        p0 = np.array([start.pose.position.x, start.pose.position.y, start.pose.position.z])
        perp = np.array([-u[1], u[0], 0.0])
        samples = [s for s in stamps if t - 1e-6 <= s <= t + MOVE + 1e-6]
        assert len(samples) == round(MOVE * 100) + 1, f"the line at t = {t} s lost samples on the way to the client"
        pts = np.array([[truth[s].pose.position.x, truth[s].pose.position.y, truth[s].pose.position.z]
                        for s in samples]) - p0
        along = pts @ u
        row = []
        for length in LENGTHS:
            i = int(np.argmax(along >= length))
            assert along[i] >= length
            w = (length - along[i - 1]) / (along[i] - along[i - 1])
            d = pts[i - 1] + w * (pts[i] - pts[i - 1])
            row.append([d @ perp, d[2]])
        out.append(row)
    return np.array(out)   # (runs, lengths, 2)


def test_line_variance_is_sigma_m_squared_times_length_and_sensor_covariance(sim_harness):
    sigma_m, sigma_c, sigma_r = 3e-3, 2e-4, 1e-3
    h = sim_harness(topics=("tool_pose", "ground_truth/tool_pose"), real_time_factor=10.0, start_paused=True,
                sigma_m=sigma_m, sigma_c=sigma_c, sigma_c_orientation=sigma_r, seed=11)
    plan = run_lines(h, 230)
    truth = by_stamp(h.received("ground_truth/tool_pose"))
    d = crossings(truth, plan)
    assert d.shape[0] == 230
    for j, length in enumerate(LENGTHS):
        x = d[:, j, :].reshape(-1) / (sigma_m * math.sqrt(length))
        chi2 = float(np.sum(x**2))
        lo, hi = stats.chi2.ppf([0.000125, 0.999875], x.size)
        assert lo < chi2 < hi, (length, chi2 / x.size)
        assert abs(x.mean()) < 4.0 / math.sqrt(x.size)

    measured = by_stamp(h.received("tool_pose"))
    common = sorted(set(measured) & set(truth))
    assert len(common) > 0.95 * len(truth) > 10000
    pos = np.array([[measured[s].pose.pose.position.x - truth[s].pose.position.x,
                     measured[s].pose.pose.position.y - truth[s].pose.position.y,
                     measured[s].pose.pose.position.z - truth[s].pose.position.z] for s in common])
    rot = np.array([_rotation_error(measured[s].pose.pose.orientation, truth[s].pose.orientation) for s in common])
    err = np.hstack([pos, rot])
    sig = np.array([sigma_c] * 3 + [sigma_r] * 3)
    n = len(err)
    z = err / sig
    lo, hi = stats.chi2.ppf([0.0001, 0.9999], n)
    for k in range(6):
        assert abs(z[:, k].mean()) < 4.5 / math.sqrt(n), k
        assert lo < float(np.sum(z[:, k] ** 2)) < hi, k
    corr = np.corrcoef(z.T)
    assert np.max(np.abs(corr - np.eye(6))) < 4.5 / math.sqrt(n)
    cov = np.array(measured[common[0]].pose.covariance).reshape(6, 6)
    assert np.allclose(cov, np.diag(sig**2), rtol=1e-12, atol=0.0)


def _rotation_error(qm, qt):
    """Rotation vector [rad] of q_m * q_t^-1 (small angles)."""
    a = np.array([qm.x, qm.y, qm.z, qm.w])
    b = np.array([-qt.x, -qt.y, -qt.z, qt.w])
    x = a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1]
    y = a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0]
    zz = a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3]
    w = a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2]
    s = 1.0 if w >= 0 else -1.0
    return 2.0 * s * np.array([x, y, zz])


def test_noise_free_lines_follow_the_ideal_line(sim_harness):
    h = sim_harness(topics=("ground_truth/tool_pose",), real_time_factor=10.0, start_paused=True, sigma_m=0.0)
    plan = run_lines(h, 6)
    truth = by_stamp(h.received("ground_truth/tool_pose"))
    worst = 0.0
    for t, u in plan:
        p0 = truth[round(t, 6)].pose.position
        start = np.array([p0.x, p0.y, p0.z])
        for s in sorted(truth):
            if t - 1e-6 <= s <= t + PERIOD - 0.01 + 1e-6:
                p = truth[s].pose.position
                d = np.array([p.x, p.y, p.z]) - start
                worst = max(worst, float(np.linalg.norm(d - (d @ u) * u)))
        end = truth[round(t + PERIOD - 0.01, 6)].pose.position
        assert (np.array([end.x, end.y, end.z]) - start) @ u > 0.08
    assert worst < 1e-3
    assert to_seconds(h.received("ground_truth/tool_pose")[-1].header.stamp) >= plan[-1][0]
