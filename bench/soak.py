"""Soak (issue 9): puma_sim publishing at 1 kHz with the estimator and the planner running, for minutes.

    ./dev exec python bench/soak.py --minutes 10          # the long run (not in CI)
    ./dev exec python bench/soak.py --minutes 0.2         # the smoke run the tests call

puma_sim (tool_pose, joint_states, wrenches and /clock at ``--rate`` Hz, real time), the
uncertainty_estimator (subscribed to cmd_vel and tool_pose, ``~/fit`` every ``--fit-period`` s)
and the planner (fed by the estimator's latched estimate, ``~/plan_velocity_profile`` every
``--plan-period`` s) run as processes of their own; this process drives a slow back-and-forth
cmd_vel (20 Hz) and measures:

* resident memory (psutil, every process tree) sampled every 2 s: growth = median of the last
  fifth minus the median of the first fifth after ``--warmup`` s;
* publishing deadlines of tool_pose as a subscriber sees them: the simulation stamps with its
  clock, which runs at wall speed (real_time_factor 1), so a message's lateness is (arrival wall
  time - stamp) above the smallest such value seen; a deadline is missed when it is later than
  ``--deadline-ms`` (default 10 ms = 10 periods), or when its slot never arrives (a gap in the
  stamps); both as a fraction of the slots;
* callback latency of each node: the round trip of a trivial service (``get_parameters``) that
  queues behind the node's subscription callbacks, every 2 s; growth = median of the last fifth
  over the median of the first fifth.

Prints one line per figure and, with ``--json PATH``, writes them; exit code 0 when every
criterion holds (RSS growth < ``--max-rss-growth-mb``, missed < ``--max-missed``, latency growth
< ``--max-latency-growth`` x + 5 ms), 1 otherwise, 2 when a node dies.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import struct
import sys
import threading
import time
from pathlib import Path

from puma_uncertainty.clients.processes import NodeProcess

NODES = ("puma_sim", "uncertainty_estimator", "planner")


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="duration of the measurement [min] (default 10)")
    p.add_argument("--rate", type=float, default=1000.0, help="puma_sim publish rate [Hz] (default 1000)")
    p.add_argument("--warmup", type=float, default=None, help="seconds left out at the start (default: 10 %%, "
                   "at most 30 s)")
    p.add_argument("--deadline-ms", type=float, default=10.0, help="lateness counted as a missed deadline [ms]")
    p.add_argument("--fit-period", type=float, default=30.0, help="estimator ~/fit period [s]")
    p.add_argument("--plan-period", type=float, default=30.0, help="planner ~/plan_velocity_profile period [s]")
    p.add_argument("--max-rss-growth-mb", type=float, default=5.0)
    p.add_argument("--max-missed", type=float, default=0.01)
    p.add_argument("--max-latency-growth", type=float, default=2.0)
    p.add_argument("--logs", type=Path, default=None, help="directory for the nodes' output (default: a temp dir)")
    p.add_argument("--json", type=Path, default=None, help="write the figures here")
    p.add_argument("--node-param", action="append", default=[], metavar="NODE:NAME=VALUE",
                   help="extra node parameter (repeatable)")
    return p.parse_args(argv)


def rss_mb(pid: int) -> float:
    import psutil

    try:
        proc = psutil.Process(pid)
        total = proc.memory_info().rss
        for child in proc.children(recursive=True):
            try:
                total += child.memory_info().rss
            except psutil.NoSuchProcess:
                pass
        return total / 2**20
    except psutil.NoSuchProcess:
        return math.nan


def fifths(values: list[float]) -> tuple[float, float]:
    """Medians of the first and the last fifth (at least one value each)."""
    if not values:
        return math.nan, math.nan
    k = max(1, len(values) // 5)
    return statistics.median(values[:k]), statistics.median(values[-k:])


def run(args: argparse.Namespace) -> tuple[dict, int]:
    from puma_uncertainty.ros.dds import apply_dds_profile

    apply_dds_profile()
    import rclpy
    from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped
    from nav_msgs.srv import GetPlan
    from rcl_interfaces.srv import GetParameters
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from std_srvs.srv import Trigger

    from puma_uncertainty.ros.qos import COMMANDS, SENSOR_STREAM
    from puma_uncertainty.ros.spinning import spin_in_thread

    import tempfile

    logs = args.logs or Path(tempfile.mkdtemp(prefix="puma_soak_"))
    logs.mkdir(parents=True, exist_ok=True)
    rate = f"{args.rate:.1f}"  # a double: "-p publish_rate:=1000" would be an integer
    params = {
        "puma_sim": {"publish_rate": rate, "joint_state_rate": rate, "clock_rate": rate, "real_time_factor": "1.0"},
        "uncertainty_estimator": {},
        "planner": {},
    }
    for text in args.node_param:
        node, _, rest = text.partition(":")
        key, _, value = rest.partition("=")
        params.setdefault(node, {})[key] = value
    duration = 60.0 * args.minutes
    warmup = args.warmup if args.warmup is not None else min(30.0, 0.1 * duration)
    procs: dict[str, NodeProcess] = {}
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("soak_monitor", context=context)
    executor = SingleThreadedExecutor(context=context)  # a thread pool per 1 kHz callback cost a core
    executor.add_node(node)
    spinning = spin_in_thread(executor)
    exit_code = 0
    figures: dict = {"minutes": args.minutes, "rate_hz": args.rate, "deadline_ms": args.deadline_ms,
                     "warmup_s": warmup, "logs": str(logs)}
    try:
        for name in NODES:
            procs[name] = NodeProcess(name, f"puma_uncertainty.nodes.{name}", logs / f"{name}.log", params[name])
            procs[name].start()
        # wait for the nodes
        deadline = time.monotonic() + 120
        wanted = {"/puma_sim/reset", "/uncertainty_estimator/fit", "/planner/plan_velocity_profile"}
        while not wanted <= {n for n, _ in node.get_service_names_and_types()}:
            for p in procs.values():
                if not p.alive():
                    raise SystemExit(f"{p.name} exited ({p.proc.returncode}): {p.log_text()[-2000:]}")
            if time.monotonic() > deadline:
                raise SystemExit("the nodes did not come up within 120 s")
            time.sleep(0.2)

        lock = threading.Lock()
        arrivals: list[tuple[float, float]] = []  # (wall, stamp)

        def on_pose(data: bytes) -> None:
            # raw: only the stamp is read (CDR: 4-byte encapsulation header, then header.stamp's
            # int32 sec and uint32 nanosec); deserialising the whole message at 1 kHz made this
            # monitor the busiest process of the soak, and its own lag read as the node's
            now = time.time()
            sec, nanosec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
            with lock:
                arrivals.append((now, sec + 1e-9 * nanosec))

        node.create_subscription(PoseWithCovarianceStamped, "/tool_pose", on_pose, SENSOR_STREAM, raw=True)
        cmd = node.create_publisher(TwistStamped, "/cmd_vel", COMMANDS)
        clients = {n: node.create_client(GetParameters, f"/{n}/get_parameters") for n in NODES}
        fit = node.create_client(Trigger, "/uncertainty_estimator/fit")
        plan = node.create_client(GetPlan, "/planner/plan_velocity_profile")

        def call(client, request, timeout=30.0):
            future = client.call_async(request)
            done = threading.Event()
            future.add_done_callback(lambda _f: done.set())
            start = time.perf_counter()
            ok = done.wait(timeout)
            return (time.perf_counter() - start) if ok else math.nan, future.result() if ok else None

        rss: dict[str, list[float]] = {n: [] for n in NODES}
        latency: dict[str, list[float]] = {n: [] for n in NODES}
        fits = plans = 0
        fit_s: list[float] = []
        plan_s: list[float] = []
        t0 = time.monotonic()
        next_sample = next_fit = next_plan = t0 + warmup
        k = 0
        while time.monotonic() - t0 < warmup + duration:
            now = time.monotonic()
            for p in procs.values():
                if not p.alive():
                    raise SystemExit(f"{p.name} died ({p.proc.returncode}): {p.log_text()[-2000:]}")
            # slow back and forth along x, 2 cm amplitude: the arm stays where it started
            msg = TwistStamped()
            msg.header.frame_id = "base_link"
            msg.twist.linear.x = 0.02 * math.cos(2 * math.pi * k / 200.0)
            cmd.publish(msg)
            k += 1
            if now >= next_sample:
                next_sample += 2.0
                for n, p in procs.items():
                    rss[n].append(rss_mb(p.proc.pid))
                    dt, _ = call(clients[n], GetParameters.Request(names=["use_sim_time"]), 10.0)
                    latency[n].append(dt)
            if now >= next_fit:
                next_fit += args.fit_period
                fit_s.append(call(fit, Trigger.Request(), 60.0)[0])
                fits += 1
            if now >= next_plan:
                next_plan += args.plan_period
                req = GetPlan.Request()
                for pose, z in ((req.start, 0.6), (req.goal, 0.45)):
                    pose.header.frame_id = "base_link"
                    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 0.6, -0.15, z
                    pose.pose.orientation.y = 1.0
                plan_s.append(call(plan, req, 120.0)[0])
                plans += 1
            time.sleep(0.05)
        end_wall = time.time()
        with lock:
            data = list(arrivals)
        figures.update(_deadlines(data, t_from=end_wall - duration, period=1.0 / args.rate,
                                  deadline=1e-3 * args.deadline_ms))
        figures["fits"], figures["plans"] = fits, plans
        figures["fit_first_ms"], figures["fit_last_ms"] = (round(1e3 * fit_s[0], 1), round(1e3 * fit_s[-1], 1)) \
            if fit_s else (math.nan, math.nan)
        figures["plan_first_ms"], figures["plan_last_ms"] = (round(1e3 * plan_s[0], 1), round(1e3 * plan_s[-1], 1)) \
            if plan_s else (math.nan, math.nan)
        for n in NODES:
            first, last = fifths(rss[n])
            figures[f"{n}.rss_start_mb"] = round(first, 2)
            figures[f"{n}.rss_end_mb"] = round(last, 2)
            figures[f"{n}.rss_growth_mb"] = round(last - first, 2)
            lat = [x for x in latency[n] if math.isfinite(x)]
            a, b = fifths(lat)
            figures[f"{n}.latency_start_ms"] = round(1e3 * a, 3)
            figures[f"{n}.latency_end_ms"] = round(1e3 * b, 3)
            figures[f"{n}.latency_timeouts"] = len(latency[n]) - len(lat)
        ok = True
        for n in NODES:
            if not figures[f"{n}.rss_growth_mb"] < args.max_rss_growth_mb:
                ok = False
            a, b = figures[f"{n}.latency_start_ms"], figures[f"{n}.latency_end_ms"]
            if not b <= args.max_latency_growth * a + 5.0 or figures[f"{n}.latency_timeouts"]:
                ok = False
        if not figures["missed_fraction"] < args.max_missed:
            ok = False
        figures["ok"] = ok
        exit_code = 0 if ok else 1
    except SystemExit as error:
        figures["error"] = str(error)
        figures["ok"] = False
        exit_code = 2
    finally:
        for p in procs.values():
            code = p.stop(grace=20.0)
            figures[f"{p.name}.exit_code"] = code
        executor.shutdown(timeout_sec=5)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        spinning.join(timeout=5)
    return figures, exit_code


def _deadlines(arrivals: list[tuple[float, float]], t_from: float, period: float, deadline: float) -> dict:
    """Missed publishing deadlines of one stream (module docstring)."""
    window = [(w, s) for w, s in arrivals if w >= t_from]
    if len(window) < 2:
        return {"received": len(window), "missed_fraction": 1.0, "late": 0, "lost_slots": 0, "slots": 0}
    window.sort(key=lambda ws: ws[1])
    stamps = [s for _, s in window]
    slots = int(round((stamps[-1] - stamps[0]) / period)) + 1
    distinct = len(set(round(s / period) for s in stamps))
    lost = max(0, slots - distinct)
    offsets = [w - s for w, s in window]
    base = min(offsets)
    lateness = sorted(o - base for o in offsets)
    late = sum(1 for x in lateness if x > deadline)

    def pct(q: float) -> float:
        return round(1e3 * lateness[min(len(lateness) - 1, int(q * len(lateness)))], 3)

    return {"received": len(window), "slots": slots, "lost_slots": lost, "late": late,
            "missed_fraction": round((late + lost) / slots, 6), "lateness_p50_ms": pct(0.5),
            "lateness_p99_ms": pct(0.99), "lateness_max_ms": round(1e3 * lateness[-1], 3)}


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    figures, code = run(args)
    for key, value in figures.items():
        print(f"{key:40s} = {value}", flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return code


if __name__ == "__main__":
    sys.exit(main())
