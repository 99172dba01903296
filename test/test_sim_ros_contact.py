"""puma_sim over ROS: pressing on the table (wrist wrench vs pybullet's contact force, static
reading = weight beyond the sensor), and the compliant mode's stick / slide against a wall."""
import math

import numpy as np
import pytest

from ros_helpers import by_stamp

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

HX, HY, HZ = 0.5963, -0.15005, 0.4679
TABLE_TOP = 0.3679
WEIGHT = 0.25 * 9.81


def force(msg):
    f = msg.wrench.force
    return np.array([f.x, f.y, f.z])


@pytest.mark.parametrize("compliant", [False, True])
def test_pressing_on_the_table(sim_harness, compliant):
    h = sim_harness(topics=("ground_truth/wrist_wrench", "wrist_wrench"), real_time_factor=5.0, start_paused=True,
                sigma_m=0.0, compliant=compliant, block_enabled=False, hole_enabled=False, cmd_vel_timeout=5.0)
    t = 0.1
    gap = HZ - TABLE_TOP - 0.001
    h.send_velocity([0, 0, -0.05], stamp=t)
    h.send_velocity([0, 0, 0], stamp=t + gap / 0.05)
    press = 0.004 if not compliant else 0.01
    h.send_velocity([0, 0, -press], stamp=t + gap / 0.05 + 0.1)
    h.wait_for(lambda: h.node.sim.pending_commands == 3, 10.0)
    h.pause(False)
    end = t + gap / 0.05 + 0.1 + 0.45
    h.wait_sim(end)
    h.pause(True)
    contact = h.node.sim.contact()       # paused: the state of the last published stamp
    truth = by_stamp(h.received("ground_truth/wrist_wrench"))
    last = truth[max(truth)]
    # static, free: the weight of what lies beyond the sensor (sensor z points down)
    assert force(truth[round(t, 6)]) == pytest.approx([0, 0, -WEIGHT], abs=1e-3)
    # pressing: the normal force pybullet reports, minus that weight, along the sensor's z
    assert contact.in_contact and contact.normal_force > 5.0
    # the sensor's sample is of the latest control tick, up to one control period before the
    # paused state: allow the force's growth over that period (0.4 N pressing rigidly)
    stamps = sorted(truth)
    growth = (abs(force(last)[2] - force(truth[stamps[-2]])[2]) / (stamps[-1] - stamps[-2])
              * h.node.sim.control_period)
    assert force(last)[2] == pytest.approx(contact.normal_force - WEIGHT, rel=1e-3, abs=0.05 + growth)
    if compliant:
        assert contact.normal_force == pytest.approx(press / 1e-3, rel=0.02)
    measured = [force(m)[2] - force(truth[s])[2] for s, m in by_stamp(h.received("wrist_wrench")).items()
                if s in truth]
    assert np.std(measured) == pytest.approx(0.1, rel=0.3)   # sigma_force


@pytest.mark.parametrize("degrees,slides", [(10.0, False), (45.0, True)])
def test_compliant_wall_sticks_inside_and_slides_outside_the_friction_cone(sim_harness, degrees, slides):
    # A wall (the block, made tall) with its face at x = HX + 0.03, facing the tool.
    h = sim_harness(topics=("ground_truth/tool_pose",), real_time_factor=5.0, start_paused=True, sigma_m=0.0,
                compliant=True, friction_coefficient=0.3, hole_enabled=False, block_size=[0.1, 0.4, 0.15],
                block_position=[HX + 0.08, HY])
    th = math.radians(degrees)
    h.send_velocity(0.02 * np.array([math.cos(th), math.sin(th), 0.0]), stamp=0.1)
    for k in range(1, 6):   # keep it in force (cmd_vel_timeout 0.5 s)
        h.send_velocity(0.02 * np.array([math.cos(th), math.sin(th), 0.0]), stamp=0.1 + 0.4 * k)
    h.wait_for(lambda: h.node.sim.pending_commands == 6, 10.0)
    h.pause(False)
    h.wait_sim(2.5)
    h.pause(True)
    poses = by_stamp(h.received("ground_truth/tool_pose"))
    a, b = poses[1.7].pose.position, poses[2.4].pose.position   # contact by 1.6 s
    assert a.x == pytest.approx(HX + 0.02, abs=1e-3) and b.x == pytest.approx(a.x, abs=2e-4)
    if slides:
        assert b.y - a.y == pytest.approx(0.02 * (math.sin(th) - 0.3 * math.cos(th)) * 0.7, rel=0.05)
    else:
        assert abs(b.y - a.y) < 2e-4
