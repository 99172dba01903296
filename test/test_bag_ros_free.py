"""bag/ and estimation/ are ROS-free: they import, and the offline estimate runs, with rclpy unimportable."""
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent('''
    import importlib, pkgutil, sys

    class Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("rclpy", "rosidl_runtime_py", "rpyutils"):
                raise ModuleNotFoundError(f"No module named {name!r} (blocked by the test)")
            return None

    sys.meta_path.insert(0, Block())
    import puma_uncertainty.bag, puma_uncertainty.estimation
    for package in (puma_uncertainty.bag, puma_uncertainty.estimation):
        for info in pkgutil.iter_modules(package.__path__):
            importlib.import_module(f"{package.__name__}.{info.name}")
    import numpy as np
    from rosbags.typesys import Stores, get_typestore
    from puma_uncertainty.bag.writer import BagWriter
    from puma_uncertainty.estimation.offline import estimate_from_bag
    from puma_uncertainty.protocols.control import ControlUncertaintyProtocol, simulate
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    ex = simulate(ControlUncertaintyProtocol(n_directions=8, n_runs=2, places=(("m", (0.6, -0.15, 0.5)),)),
                  5e-4, 0.01, np.random.default_rng(1))
    def header(n):
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=n // 10**9, nanosec=n % 10**9),
                                        frame_id="base_link")
    def vec(x, kind="Vector3"):
        return T["geometry_msgs/msg/" + kind](x=float(x[0]), y=float(x[1]), z=float(x[2]))
    rows = []
    for t, v in zip(ex.command_times, ex.command_velocities):
        n = int(round(t * 1e9))
        rows.append((n, "/cmd_vel", "geometry_msgs/msg/TwistStamped", T["geometry_msgs/msg/TwistStamped"](
            header=header(n), twist=T["geometry_msgs/msg/Twist"](linear=vec(v), angular=vec((0, 0, 0))))))
    for t, p in zip(ex.pose_times, ex.pose_positions):
        n = int(round(t * 1e9))
        pose = T["geometry_msgs/msg/Pose"](position=vec(p, "Point"),
                                           orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
        rows.append((n, "/tool_pose", "geometry_msgs/msg/PoseStamped",
                     T["geometry_msgs/msg/PoseStamped"](header=header(n), pose=pose)))
    with BagWriter(sys.argv[1], "sqlite3") as w:
        for n, topic, kind, msg in sorted(rows, key=lambda r: r[0]):
            if not w.has_topic(topic):
                w.add_topic(topic, kind)
            w.write(topic, bytes(ts.serialize_cdr(msg, kind)), n)
    print(estimate_from_bag(sys.argv[1]).n_runs)
    assert "rclpy" not in sys.modules
''')


def test_bag_and_estimation_import_and_estimate_without_rclpy(tmp_path):
    done = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path / "bag")], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["16"]
