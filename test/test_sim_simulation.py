"""sim.simulation (ROS-free): kinematics at home, tracking, limits, wrench, contact, compliance, noise."""
import math

import numpy as np
import pytest
from scipy import stats

from puma_uncertainty.sim.fixtures import BoxFixture, PrismFixture, notch_polygon
from puma_uncertainty.sim.simulation import HOME, PumaSimulation, SimConfig

G = 9.81
HX, HY, HZ = 0.5963, -0.15005, 0.4679   # tool0 at home
TABLE_TOP = 0.3679


@pytest.fixture
def make():
    sims = []

    def factory(**kwargs):
        sim = PumaSimulation(SimConfig(**kwargs))
        sims.append(sim)
        return sim
    yield factory
    for sim in sims:
        sim.close()


def test_home_pose_points_down(make):
    sim = make()
    pos, quat = sim.tool_pose()
    assert pos == pytest.approx([HX, HY, HZ], abs=2e-4)
    z_axis = np.array([2 * (quat[0] * quat[2] + quat[3] * quat[1]), 2 * (quat[1] * quat[2] - quat[3] * quat[0]),
                       1 - 2 * (quat[0] ** 2 + quat[1] ** 2)])
    assert z_axis == pytest.approx([0, 0, -1], abs=1e-6)
    assert np.allclose(sim.joint_positions(), HOME, atol=1e-9)


def test_noise_free_line_within_a_millimetre_and_tracks_the_setpoint(make):
    sim = make(sigma_m=0.0)
    start = sim.tool_pose()[0]
    v = np.array([0.06, -0.08, 0.0])   # 0.1 m/s
    sim.set_tool_velocity(v, start_time=0.1, timeout=1.0)
    worst = 0.0
    direction = v / np.linalg.norm(v)
    while sim.time < 1.2:
        sim.step(20)
        d = sim.tool_pose()[0] - start
        worst = max(worst, float(np.linalg.norm(d - (d @ direction) * direction)))
    end = sim.tool_pose()[0]
    assert worst < 1e-3
    assert end - start == pytest.approx(v * 1.0, abs=1e-5)   # 0.1 m of path, stamps honoured
    assert sim.path_length == pytest.approx(0.1, abs=1e-9)
    assert np.linalg.norm(sim.setpoint - end) < 1e-5


def test_future_stamped_command_starts_on_time(make):
    sim = make(sigma_m=0.0)
    start = sim.tool_pose()[0]
    sim.set_tool_velocity([0.0, 0.0, 0.05], start_time=0.5, timeout=0.2)
    sim.step(500)
    assert np.linalg.norm(sim.tool_pose()[0] - start) < 1e-5
    sim.step(400)
    assert sim.tool_pose()[0][2] - start[2] == pytest.approx(0.05 * 0.2, abs=1e-5)  # timeout after its stamp


def test_joint_limits_are_never_exceeded(make):
    sim = make(sigma_m=0.0, max_tool_speed=0.5)
    lower, upper = sim.joint_lower, sim.joint_upper
    # Reach far out (beyond the workspace) and up, then a joint move to near a limit.
    sim.set_tool_velocity([0.5, 0.0, 0.3], timeout=4.0)
    for _ in range(200):
        sim.step(20)
        q = sim.joint_positions()
        assert np.all(q >= lower - 1e-6) and np.all(q <= upper + 1e-6)
    target = np.array(HOME)
    target[4] = upper[4] - 1e-4
    sim.set_joint_targets([target], [1.0])
    for _ in range(100):
        sim.step(20)
        q = sim.joint_positions()
        assert np.all(q >= lower - 1e-6) and np.all(q <= upper + 1e-6)


def test_joint_trajectory_reaches_its_points_and_refuses_bad_ones(make):
    sim = make(sigma_m=0.0)
    goal = np.array(HOME) + np.array([0.1, -0.05, 0.05, 0.0, 0.1, 0.2])
    assert not sim.set_joint_targets([goal], [1.0], start_time=0.2)
    sim.step(1300)
    assert np.allclose(sim.joint_positions(), goal, atol=1e-4)
    with pytest.raises(ValueError, match="unknown joint"):
        sim.set_joint_targets([[0.0]], [1.0], names=["elbow"])
    with pytest.raises(ValueError, match="shape"):
        sim.set_joint_targets([[0.0, 0.1]], [1.0], names=["joint_1"])
    with pytest.raises(ValueError, match="limits"):
        sim.set_joint_targets([[10.0]], [1.0], names=["joint_1"])
    with pytest.raises(ValueError, match="increasing"):
        sim.set_joint_targets([[0.1], [0.2]], [1.0, 1.0], names=["joint_1"])
    with pytest.raises(ValueError, match="finite"):
        sim.set_tool_velocity([math.nan, 0, 0])


def test_static_wrench_is_the_weight_beyond_the_sensor(make):
    sim = make()
    sim.step(200)
    w = sim.wrench()
    weight = sim.tool_mass_beyond_sensor * G
    assert sim.tool_mass_beyond_sensor == pytest.approx(0.25)
    # Sensor z points down: the arm holds the tool up.
    assert w[:3] == pytest.approx([0.0, 0.0, -weight], abs=1e-3)
    assert w[3:] == pytest.approx([0.0, 0.0, 0.0], abs=1e-4)


def _descend_and_press(sim, press_speed, seconds):
    sim.set_tool_velocity([0, 0, -0.05], timeout=(HZ - TABLE_TOP - 0.001) / 0.05)
    sim.step(int((HZ - TABLE_TOP - 0.001) / 0.05 * 1000) + 10)
    sim.set_tool_velocity([0, 0, -press_speed], timeout=seconds)
    sim.step(int(seconds * 1000))


@pytest.mark.parametrize("compliant", [False, True])
def test_pressing_on_the_table_wrench_matches_contact_force(make, compliant):
    table = BoxFixture("table", (0.7, 1.2, 0.05), (0.65, 0, TABLE_TOP))
    sim = make(sigma_m=0.0, compliant=compliant, fixtures=(table,))
    _descend_and_press(sim, 0.004 if not compliant else 0.01, 0.5)
    sim.step(-sim.step_count % round(sim.config.physics_rate / sim.config.control_rate))
    contact = sim.contact()   # at a control tick, where the wrist sensor samples (the force grows)
    assert contact.in_contact and contact.fixtures == ("table",)
    w = sim.wrench()
    weight = sim.tool_mass_beyond_sensor * G
    assert contact.normal_force > 5.0
    assert w[2] == pytest.approx(contact.normal_force - weight, rel=1e-3, abs=0.05)
    assert contact.force[:2] == pytest.approx([0, 0], abs=0.1 * contact.normal_force)
    if compliant:
        # generalized damper: the force settles at v_in / A
        assert contact.normal_force == pytest.approx(0.01 / sim.config.admittance, rel=0.02)


def _wall_run(make, degrees, mu=0.3):
    wall = BoxFixture("wall", (0.1, 0.4, 0.3), (HX + 0.08, HY, 0.52))   # face at x = HX + 0.03
    sim = make(sigma_m=0.0, compliant=True, friction_coefficient=mu, fixtures=(wall,))
    th = math.radians(degrees)
    sim.set_tool_velocity(0.02 * np.array([math.cos(th), math.sin(th), 0.0]), timeout=2.5)
    sim.step(1500)   # contact after ~1 s
    assert sim.contact().in_contact
    before = sim.tool_pose()[0]
    sim.step(1000)
    after = sim.tool_pose()[0]
    return sim, before, after, th


def test_compliant_inside_the_friction_cone_sticks(make):
    sim, before, after, _ = _wall_run(make, 10.0)
    assert sim.damper_state == "stick"
    assert np.linalg.norm(after - before) < 2e-4
    assert before[0] == pytest.approx(HX + 0.02, abs=1e-3)   # wall face minus tool radius


def test_compliant_outside_the_friction_cone_slides(make):
    sim, before, after, th = _wall_run(make, 45.0)
    assert sim.damper_state == "slide"
    assert after[1] - before[1] == pytest.approx(0.02 * (math.sin(th) - 0.3 * math.cos(th)) * 1.0, rel=0.05)
    assert abs(after[0] - before[0]) < 2e-4


def test_notch_fixture_surface_is_where_the_polygon_says(make):
    # The notch bottom edge (goal edge) lies at local y = 0; the tool (radius 0.01) enters from -y.
    hole = PrismFixture("hole", tuple(map(tuple, notch_polygon())), 0.15, (HX, HY + 0.08, TABLE_TOP + 0.15))
    sim = make(sigma_m=0.0, compliant=True, fixtures=(hole,))
    sim.set_tool_velocity([0, 0.02, 0], timeout=5.0)
    sim.step(4000)
    pos = sim.tool_pose()[0]
    assert sim.contact().fixtures == ("hole",) and sim.damper_state == "stick"
    assert pos[1] == pytest.approx(HY + 0.08 - 0.01, abs=5e-4)


def test_same_seed_same_run_and_reset_reproduces(make):
    def run(sim):
        sim.set_tool_velocity([0.05, 0.02, -0.01], start_time=0.01, timeout=0.3)
        out = []
        for _ in range(30):
            sim.step(10)
            m = sim.measure()
            out.append(np.concatenate([m.tool_position, m.joint_positions, m.wrench, sim.tool_pose()[0]]))
        return np.array(out)
    a, b = make(seed=7, sigma_w0=0.002), make(seed=7, sigma_w0=0.002)
    ra, rb = run(a), run(b)
    assert np.array_equal(ra, rb)
    assert np.array_equal(a.fixtures()[0].offset, b.fixtures()[0].offset)
    a.reset(seed=7)
    assert np.array_equal(run(a), ra)
    c = make(seed=8)
    assert not np.array_equal(run(c), ra)


def test_environment_offsets_follow_eq5(make):
    sigma_w0, sigma_w = 0.003, 0.01
    sensed = np.array([HX, HY, HZ])
    sim = make(sigma_w0=sigma_w0, sigma_w=sigma_w, sensed_point=tuple(sensed))
    nominal = np.array(sim.fixture("block").nominal.position)
    var = sigma_w0**2 + sigma_w**2 * np.linalg.norm(nominal - sensed)
    offsets = []
    for _ in range(100):
        sim.reset()
        offsets.append(sim.fixture("block").offset)
        true = np.array(sim.fixture("block").true.position)
        assert true == pytest.approx(nominal + offsets[-1])
    x = np.array(offsets).reshape(-1)
    chi2 = float(np.sum(x**2) / var)
    assert stats.chi2.ppf(0.0005, x.size) < chi2 < stats.chi2.ppf(0.9995, x.size)


def test_measurement_covariance_with_quantization(make):
    sim = make(sigma_c=2e-4, quantization=1.778e-4, sigma_c_orientation=1e-3)
    truth = sim.tool_pose()[0]
    errors = np.array([sim.measure().tool_position - truth for _ in range(4000)])
    cov = sim.tool_covariance()
    var = np.diag(cov)[:3]
    assert var == pytest.approx(2e-4**2 + 1.778e-4**2 / 12)
    n = len(errors)
    for k in range(3):
        assert abs(errors[:, k].mean()) < 4.0 * math.sqrt(var[k] / n)
        chi2 = float(np.sum(errors[:, k] ** 2) / var[k])
        # Sheppard's correction is approximate: allow 5 % beyond the chi-square band.
        assert 0.95 * stats.chi2.ppf(0.0005, n) < chi2 < 1.05 * stats.chi2.ppf(0.9995, n)
    # joint measurements consistent with the tool measurement to first order
    m = sim.measure()
    j = sim._jacobian(sim.joint_positions())
    dq = m.joint_positions - sim.joint_positions()
    assert j[:3] @ dq == pytest.approx(m.tool_position - truth, abs=1e-9)


def test_uniform_cone_moves_on_rays_with_the_matched_variance(make):
    length = 0.02
    sim = make(noise_model="uniform_cone", sigma_m=3e-3, cone_reference_length=length, fixtures=())
    v = 0.2
    lateral, ray_errors = [], []
    for k in range(200):
        th = 2 * math.pi * (k // 2 % 16) / 16 + (math.pi if k % 2 else 0.0)
        u = np.array([math.cos(th), math.sin(th), 0.0])
        perp = np.array([-u[1], u[0], 0.0])
        sim.set_tool_velocity(v * u, timeout=0.1)   # ~2 cm, then a stop: every move starts at rest
        start, s0 = sim.tool_pose()[0], sim.path_length
        samples = []
        for _ in range(2):
            sim.step(48)
            d = sim.tool_pose()[0] - start
            samples.append((np.array([d @ perp, d[2]]), sim.path_length - s0))
        (d1, s1), (d2, s2) = samples
        ray_errors.append(np.abs(d1 - d2 * s1 / s2))
        lateral.append(d2 * length / s2)
        sim.step(60)
    # straight rays: the lateral displacement is proportional to the path length
    assert np.max(ray_errors) < 2e-5   # [m]; the cone's lateral offsets here are ~1e-4..1e-3 m
    x = np.array(lateral).reshape(-1)
    chi2 = float(np.sum(x**2) / (3e-3**2 * length))
    assert stats.chi2.ppf(0.0005, x.size) < chi2 < stats.chi2.ppf(0.9995, x.size)


def test_a_stale_command_expires_at_once(make):
    sim = make(sigma_m=0.0)
    sim.step(1000)
    start = sim.tool_pose()[0]
    sim.set_tool_velocity([0.05, 0.0, 0.0], start_time=0.2, timeout=0.5)   # stamp 0.8 s in the past
    sim.step(300)
    assert np.linalg.norm(sim.tool_pose()[0] - start) < 1e-5


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_other_arms_track_lines_and_weigh_the_tool(make, robot):
    from puma_uncertainty.robot.arms import resolve_arm

    spec = resolve_arm(robot)
    sim = make(arm=spec, sigma_m=0.0)
    assert sim.joint_names == spec.joint_names and sim.joint_positions().shape == (spec.n_joints,)
    assert [f.name for f in sim.config.fixtures] == ["table", "block", "hole"] and sim.fixture_overlaps() == []
    sim.step(100)
    # static: the sensor holds the tool's weight (the spec's mass, whatever pybullet's link order)
    assert sim.wrench()[:3] == pytest.approx([0.0, 0.0, -spec.tool_mass * G], abs=1e-3)
    start = sim.tool_pose()[0]
    v = np.array([0.03, -0.04, 0.0])
    sim.set_tool_velocity(v, start_time=0.2, timeout=1.0)
    sim.step(1300)
    assert sim.tool_pose()[0] - start == pytest.approx(v, abs=1e-5)
    assert sim.measure().joint_positions.shape == (spec.n_joints,)
    with pytest.raises(ValueError, match=f"expected {spec.n_joints} joint angles"):
        SimConfig(arm=spec, home=HOME[:5]).validate()


def test_guard_trips_on_the_first_reading_over_the_force_and_reacts_after_its_delay(make):
    table = BoxFixture("table", (0.7, 1.2, 0.05), (0.65, 0, TABLE_TOP))
    sim = make(sigma_m=0.0, compliant=True, fixtures=(table,), sigma_force=0.05)
    sim.step(50)
    baseline = float(np.mean([sim.measure().wrench[2] for _ in range(10)]))
    hold = sim.config.admittance * 5.0          # the damper's equilibrium at 5 N
    sim.configure(guard_enabled=True, guard_force=baseline + 2.0, guard_delay=0.02, guard_velocity=(0, 0, -hold))
    # descend, then (queued after the contact) climb away: the guard must drop that command
    t0 = sim.time
    sim.set_tool_velocity([0, 0, -0.05], start_time=t0 + 0.001, timeout=10.0)
    sim.set_tool_velocity([0, 0, 0.05], start_time=t0 + 4.0, timeout=1.0)
    readings = []
    while sim.guard_trip is None and sim.time < t0 + 3.5:
        sim.step(10)
        readings.append((sim.time, sim.measure().wrench[2]))
    assert sim.guard_trip is not None, "no contact within 3.5 s"
    t_trip, fz = sim.guard_trip
    assert readings[-1] == (t_trip, fz) and fz > baseline + 2.0
    assert all(f <= baseline + 2.0 for _, f in readings[:-1])    # the first reading over the force
    assert sim.pending_commands == 1                             # the guard's own; the climb is gone
    sim.step(40)                                                 # the reaction at t_trip + 0.02, ramped
    assert sim.applied_velocity == pytest.approx([0, 0, -hold], abs=1e-9)
    sim.step(300)
    contact = sim.contact()
    assert contact.in_contact
    assert contact.normal_force == pytest.approx(5.0, rel=0.05)  # holding the target force
    z = sim.tool_pose()[0][2]
    sim.step(int(round((t0 + 5.5 - sim.time) * 1000)))           # past the climb's stamp and timeout
    assert abs(sim.tool_pose()[0][2] - z) < 5e-3                 # it never climbed
    assert sim.guard_trip == (t_trip, fz)                        # it trips once
    sim.reset(keep_time=True)
    assert sim.guard_trip is None                                # re-armed by a reset


def test_guard_bias_is_the_mean_of_its_first_readings_which_cannot_trip_it(make):
    sim = make(sigma_force=0.05)
    sim.configure(guard_enabled=True, guard_force=0.5, guard_bias_samples=5)
    readings = []
    for _ in range(5):
        sim.step(10)
        assert sim.guard_bias is None and sim.guard_threshold is None      # still taking the bias
        readings.append(sim.measure().wrench[2])
    assert sim.guard_bias == sum(readings) / 5                  # the client's arithmetic, to the bit
    assert sim.guard_threshold == sum(readings) / 5 + 0.5
    # at rest, 10 sigma below the threshold: no trip; a reading not fed to the guard is not seen
    sim.configure(guard_force=-1.0)                             # re-armed: a new bias
    for _ in range(5):
        sim.measure()
    assert sim.guard_trip is None
    sim.measure_lists(guard=False)
    assert sim.guard_trip is None                               # 1 N above the bias, but not seen
    sim.measure()
    assert sim.guard_trip is not None                           # seen: it trips
    sim.reset(keep_time=True)
    assert sim.guard_trip is None and sim.guard_bias is None    # a reset arms it again
    with pytest.raises(ValueError, match="guard_bias_samples"):
        sim.configure(guard_bias_samples=-1)
    sim.configure(guard_bias_samples=0)
    assert sim.guard_bias == 0.0 and sim.guard_threshold == -1.0


def test_guard_changes_are_validated_and_re_arm_it(make):
    sim = make(sigma_force=0.0)
    sim.configure(guard_enabled=True, guard_force=-100.0)        # any reading trips it
    sim.measure()
    assert sim.guard_trip is not None
    sim.configure(guard_force=-50.0)
    assert sim.guard_trip is None
    for bad in ({"guard_velocity": (0.0, 0.0)}, {"guard_velocity": (0.0, math.nan, 0.0)},
                {"guard_force": math.inf}, {"guard_delay": -0.01}):
        with pytest.raises(ValueError, match="guard_"):
            sim.configure(**bad)
    assert sim.config.guard_force == -50.0


def test_the_wrist_sensor_is_sampled_at_the_control_ticks_not_in_the_motors_transient():
    """Moving at 0.2 m/s with the control noise on and nothing in reach: read after every physics
    step, the sampled wrench stays at its value at rest (within 0.1 N; the instantaneous reaction
    one or two steps after a tick carried up to 13 N of the tool's inertia), and a reading between
    two ticks is the sample of the latest one."""
    sim = PumaSimulation(SimConfig(compliant=True, sigma_m=0.003, seed=3))
    try:
        sim.step(100)
        rest = sim.wrench()
        sim.set_tool_velocity([0.0, 0.0, -0.2], timeout=1.0)
        dec = round(sim.config.physics_rate / sim.config.control_rate)
        assert sim.step_count % dec == 0
        at_tick, deviation = rest, 0.0
        for _ in range(240):   # 4.8 cm down; the table is 10 cm below the home tool tip
            sim.step(1)
            if sim.step_count % dec == 0:
                at_tick = sim.wrench()
            else:
                assert np.array_equal(sim.wrench(), at_tick)
            deviation = max(deviation, abs(sim.wrench()[2] - rest[2]))
        assert not sim.contact().in_contact
        assert deviation < 0.1, deviation
    finally:
        sim.close()


def test_sim_config_defaults_are_the_parameter_rows():
    """One source: SimConfig's defaults are puma_sim's Param rows (sim.parameters)."""
    from puma_uncertainty.sim.parameters import SIM_FIELDS, parameter_table

    rows = {r.name: r.default for r in parameter_table()}
    config = SimConfig()
    for name in SIM_FIELDS:
        default = rows[name]
        assert getattr(config, name) == (tuple(default) if isinstance(default, list) else default), name
    assert config.seed == rows["seed"] and config.sigma_w == rows["sigma_w"]
