"""The suite's control-uncertainty step (paper Figs. 2-5): lines on N simulators, one merged estimate.

The protocol's lines come in *stars*: one place, one repetition, every direction.  The step
starts ``options["sims"]`` simulators of its own, each with its estimator, in namespaces
``sim_0`` ... ``sim_{N-1}`` (``/sim_<i>/puma_sim``, ``/sim_<i>/uncertainty_estimator``,
topics ``/sim_<i>/cmd_vel``, ``/sim_<i>/tool_pose``, ``/sim_<i>/clock``), and hands the stars out
to whichever simulator is free.  Before a star the client sets the simulator's ``seed`` to
:func:`star_seed` (master seed, place, repetition) and resets it (paused, at an exact time), then
queues the star's lines in simulation time (:mod:`puma_uncertainty.clients.control`): a star's noise is
the same whichever simulator runs it and whatever ran before.

Per-simulator estimators, merged: each ``sim_<i>/uncertainty_estimator`` collects its simulator's
commands and poses and saves them (``state_file``) when asked to fit at the end; the step cuts each
star's runs on times relative to the star's reset (:mod:`puma_uncertainty.estimation.merge`),
orders them by line index and fits them together.  So the estimate depends on the seed and the
protocol only: ``--sims 1`` and ``--sims 3`` give the same numbers to the last bit.  The merged
estimate is published on ``/uncertainty/estimate`` (latched) for the planner.

Simulators on other hosts: the same machinery works across machines on one ROS domain, with the
DDS profile switched to the multi-host one (``PUMA_UNCERTAINTY_DDS=system``) on every host; see
docs/ARCHITECTURE.md ("Several simulators").

The simulators run as fast as they can (``real_time_factor`` 0), with the lines' rates and
acceleration limit (:func:`puma_uncertainty.protocols.control_lines.simulator_parameters`: poses at
50 Hz, a commanded velocity reached within one control period).
"""
from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_srvs.srv import Trigger

from puma_uncertainty.bag.reader import read_messages
from puma_uncertainty.clients.control import ControlUncertaintyClient
from puma_uncertainty.estimation.estimator import EstimationError, UncertaintyEstimator
from puma_uncertainty.estimation.merge import Segment, fit_runs, segment_runs
from puma_uncertainty.estimation.offline import command_numbers, pose_numbers
from puma_uncertainty.estimation.runs import STAMP_TOLERANCE, RunSet
from puma_uncertainty.estimation.settings import estimator_config
from puma_uncertainty.figures.control import control_figures, plot_chi_square_variances
from puma_uncertainty.protocols.control import DEFAULT_PLACES, ControlUncertaintyProtocol, effective_sigma_c
from puma_uncertainty.protocols.control_lines import POSE_RATE, save_commanded, simulator_parameters, stationary_window
from puma_uncertainty.ros.estimate_message import STATUS_NAME, estimate_key_values
from puma_uncertainty.ros.qos import LATCHED
from puma_uncertainty.ros.service_call import ServiceCallError, call_service
from puma_uncertainty.ros.status import status_counts
from puma_uncertainty.suite.step_api import (ClientStep, Context, LatestMessage, OwnNode, StepResult, SuiteError,
                                             run_sim_overrides)

RECORDER_LAG = 1000
"""Poses the recorder may be behind a simulator's estimator when a star starts: the poses it
missed before it subscribed, plus what a star adds while it falls behind, stay well inside the
writer's SENSOR_STREAM history."""


def _float(values: Mapping[str, str], key: str) -> float | None:
    try:
        value = float(values[key])
    except (KeyError, ValueError):
        return None
    return value if value == value else None  # NaN -> None


def estimate_results(values: Mapping[str, str], injected: Mapping[str, float | None]) -> dict[str, Any]:
    """The report's control results from the estimator's key/values (nodes/uncertainty_estimator.py)."""
    results: dict[str, Any] = {}
    for key in ("sigma_c", "sigma_m"):
        results[key] = {"injected": injected.get(key), "estimate": _float(values, key),
                        "ci": [_float(values, f"ml.{key}.low"), _float(values, f"ml.{key}.high")]}
    rows = []
    k = 1
    while f"distance.{k}.radius" in values:
        p = f"distance.{k}"
        dof = _float(values, f"{p}.dof")
        rows.append({"length_m": _float(values, f"{p}.radius"), "points": int(_float(values, f"{p}.count") or 0),
                     "variance": _float(values, f"{p}.variance"),
                     "predicted_variance": _float(values, f"{p}.predicted_variance"),
                     "statistic": _float(values, f"{p}.chi2"), "dof": None if dof is None else int(dof),
                     "p_value": _float(values, f"{p}.p"), "confidence_level": _float(values, f"{p}.confidence"),
                     "verdict": values.get(f"{p}.verdict")})
        k += 1
    results["chi_square"] = rows
    details: dict[str, Any] = {"interval_level": _float(values, "interval_level"),
                               "chi-square confidence": _float(values, "confidence"),
                               "model_accepted": values.get("model_accepted"),
                               "distances accepted": values.get("n_distances_accepted"),
                               "distances tested": values.get("n_distances_tested")}
    for prefix, label in (("ls", "least squares (paper)"), ("wls", "weighted least squares")):
        for key in ("sigma_c", "sigma_m"):
            details[f"{label} {key}"] = _float(values, f"{prefix}.{key}")
            details[f"{label} {key} interval"] = [_float(values, f"{prefix}.{key}.low"),
                                                  _float(values, f"{prefix}.{key}.high")]
    for key in ("n_runs", "n_rejected_runs", "n_crossings", "n_commands", "n_poses", "n_invalid"):
        details[key] = int(_float(values, key) or 0)
    results["details"] = details
    return results


def protocol_places(count: int) -> tuple:
    if count >= len(DEFAULT_PLACES):
        if count > len(DEFAULT_PLACES):
            raise ValueError(f"places={count}: at most {len(DEFAULT_PLACES)} (inner, middle, outer)")
        return DEFAULT_PLACES
    # one place: the middle of the workspace; two: its boundaries
    chosen = {1: ("middle",), 2: ("inner", "outer")}[count]
    return tuple(p for p in DEFAULT_PLACES if p[0] in chosen)


def star_seed(master: int, place_index: int, repetition: int) -> int:
    """puma_sim's seed for the star (place, repetition): a function of the master seed alone, never the master."""
    value = int(np.random.SeedSequence([int(master) & 0xFFFFFFFF, place_index, repetition]).generate_state(1)[0])
    value %= 2**31 - 1
    return value if value != master else (value + 1) % (2**31 - 1)


def stars(lines: Sequence[Any]) -> list[list[Any]]:
    """The lines grouped by (place, repetition), in order."""
    out: list[list[Any]] = []
    for line in lines:
        if not out or (out[-1][0].place_index, out[-1][0].repetition) != (line.place_index, line.repetition):
            out.append([])
        out[-1].append(line)
    return out


def namespaces(n: int) -> list[str]:
    if n < 1:
        raise ValueError(f"sims={n!r}: the number of simulators must be at least 1")
    return [f"sim_{i}" for i in range(n)]


class ControlStep(ClientStep):
    """Control uncertainty (module docstring)."""

    name = "control"
    nodes: Sequence[str] = ()

    def node_parameters(self, options: Mapping[str, Any]) -> dict[str, dict[str, Any]]:  # noqa: ARG002
        return {}

    @staticmethod
    def protocol(options: Mapping[str, Any]) -> Any:
        kwargs: dict[str, Any] = {"n_directions": int(options["directions"]), "n_runs": int(options["runs"]),
                                  "places": protocol_places(int(options["places"]))}
        if options.get("line_length_m"):
            kwargs["length"] = float(options["line_length_m"])
        return ControlUncertaintyProtocol(**kwargs)

    def own_nodes(self, options: Mapping[str, Any], work: Path | None = None) -> list[OwnNode]:
        protocol = self.protocol(options)
        sim = {**run_sim_overrides(options), "real_time_factor": float(options.get("real_time_factor", 0.0)),
               **simulator_parameters(protocol)}
        out = []
        for ns in namespaces(int(options.get("sims", 1))):
            out.append(OwnNode("puma_sim", ns, dict(sim), (f"/{ns}/puma_sim/reset", f"/{ns}/puma_sim/set_paused")))
            est: dict[str, Any] = {"stationary_window": stationary_window(protocol)}
            if work is not None:
                est["state_file"] = str(Path(work) / "data" / self.name / f"{ns}_samples.npz")
            out.append(OwnNode("uncertainty_estimator", ns, est, (f"/{ns}/uncertainty_estimator/fit",)))
        return out

    @staticmethod
    def injected(run_sim_overrides: Mapping[str, Any]) -> dict[str, float | None]:
        sigma_c, sigma_m = run_sim_overrides.get("sigma_c"), run_sim_overrides.get("sigma_m")
        quantization = float(run_sim_overrides.get("quantization") or 0.0)
        return {"sigma_c": None if sigma_c is None else effective_sigma_c(float(sigma_c), quantization),
                "sigma_m": None if sigma_m is None else float(sigma_m),
                "sigma_c (without quantization)": sigma_c, "quantization": quantization}

    # ------------------------------------------------------------------ running
    def run(self, context: Context) -> StepResult:
        """The stars on the simulators (:meth:`_run_stars`), then one merged estimate, its results and figures."""
        protocol = self.protocol(context.options)
        lines = protocol.lines()
        spaces = namespaces(int(context.options.get("sims", 1)))
        context.progress.total(len(lines), "line")
        commanded, segments, samples, lines_wall = self._run_stars(context, protocol, lines, spaces)
        commanded.sort(key=lambda c: c.line.index)
        segments.sort(key=lambda s: s["keys"][0])
        save_commanded(commanded, context.data_dir(self.name) / "commanded_lines.json")
        missing = self.missing_poses(samples, segments, stationary_window(protocol))
        config = estimator_config(context.node_parameters.get(f"{spaces[0]}/uncertainty_estimator", {}))
        estimate, runs, data = self.merged_estimate(samples, segments, config)
        values = dict(estimate_key_values(estimate))
        self._publish(context, estimate)
        (context.data_dir(self.name) / "estimate.json").write_text(json.dumps(values, indent=1))
        injected = self.injected(context.node_parameters.get(f"{spaces[0]}/puma_sim", {}))
        results = estimate_results(values, injected)
        # reproducible: each star's seed, lines and line starts relative to its reset [s]
        results["stars"] = [{"seed": seg["seed"], "keys": list(seg["keys"]),
                             "starts after reset [s]": [round(t - seg["t_base"], 9) for t in seg["starts"]],
                             "duration [s]": round(seg["t_end"] - seg["t_base"], 9)} for seg in segments]
        # bookkeeping, not results: wall-clock figures and the absolute simulation times of the stars
        # (they depend on how long each simulator ran before, and --sims N on which one was free)
        results["timing"] = {"lines wall time [s]": round(lines_wall, 3),
                             "lines per second (wall)": round(len(lines) / max(lines_wall, 1e-9), 3),
                             "segments": segments}
        results["details"].update({
            "lines": len(lines), "directions": protocol.n_directions, "places": [p[0] for p in protocol.places],
            "runs": protocol.n_runs, "line length [m]": protocol.length, "speed [m/s]": protocol.speed,
            "move time [s]": protocol.move_time, "settle [s]": protocol.settle, "hold [s]": protocol.hold,
            "simulators": len(spaces), "poses missing": missing,
            "injected quantization [m]": injected["quantization"],
            "injected sigma_c without quantization [m]": injected["sigma_c (without quantization)"]})
        figures = self.figures(context, values, results, runs, data, estimate)
        c, m = results["sigma_c"]["estimate"], results["sigma_m"]["estimate"]
        headline = (f"sigma_c={c:.3g} m, sigma_m={m:.3g} m^0.5 from {len(lines)} lines on {len(spaces)} "
                    f"simulator{'s' if len(spaces) > 1 else ''}; model {values.get('model_accepted')}")
        return StepResult(results=results, figures=figures, headline=headline)

    def _run_stars(self, context: Context, protocol: Any, lines: Sequence[Any], spaces: Sequence[str]) -> tuple:
        """Every star on whichever simulator of ``spaces`` is free, each from its reset and seed;
        (commanded lines, segments, each simulator's samples from its estimator, wall time [s])."""
        started = time.monotonic()
        links = _Links(context, spaces)
        try:
            # a star's first poses reach only the readers the simulator has matched by then: the
            # estimators' and the recorder's (the bag is estimated from again, offline_check)
            self._wait_for_poses(links.statuses)
            context.wait_recorded({f"/{ns}/tool_pose": 1 for ns in spaces})
            # what the estimators counted before the recorder subscribed (the simulators ran as fast
            # as they could meanwhile): read once, with every simulator paused and the counts settled
            for ns in spaces:
                links.clients[ns].set_paused(True)
            offsets = self._settled_offsets(context, links.statuses)
            commanded, segments = _drive_stars(context, protocol, lines, links, offsets)
            lines_wall = time.monotonic() - started
            # the samples of every simulator: stop them, then collect what their estimators saved
            for ns in spaces:
                links.clients[ns].set_paused(True)
            samples = {ns: self._collect(context, links.fitters[ns], ns, max(
                (s["t_end"] for s in segments if s["namespace"] == ns), default=0.0)) for ns in spaces}
        finally:
            links.close()
        return commanded, segments, samples, lines_wall

    def _collect(self, context: Context, fitter: Any, ns: str, t_last: float, timeout: float = 120.0) -> tuple:
        """The samples of ``ns``'s estimator once it has every pose up to ``t_last`` [s, that sim's clock].

        A ``~/fit`` saves them; its request can overtake poses still queued in a busy estimator, so
        the step asks again until the last pose of the last star is in.
        """
        path = context.data_dir(self.name) / f"{ns}_samples.npz"
        deadline = time.monotonic() + timeout
        while True:
            try:
                call_service(fitter, fitter.srv_type.Request(), 20.0)
            except ServiceCallError:
                pass   # no answer (a lost response): asked again below
            if path.is_file():
                arrays = self._load_samples(path)
                if arrays[2].size and float(arrays[2].max()) >= t_last - 1e-6:
                    return arrays
            if time.monotonic() > deadline:
                raise SuiteError(f"/{ns}/uncertainty_estimator has no pose up to t = {t_last:.3f} s "
                                 f"after {timeout:.0f} s")
            time.sleep(0.2)

    @staticmethod
    def missing_poses(samples: Mapping[str, tuple], segments: Sequence[Mapping[str, Any]], window: float) -> int:
        """Poses of the lines' stationary windows (the ``window`` [s] up to each line's start, both
        ends in, one every 1 / POSE_RATE s) that the estimator does not hold: 0 unless a stream
        lost messages (then the numbers may depend on N).  Only these windows are counted: the
        estimator keeps them whatever it drops (estimation.runs.usable_poses)."""
        per_window = int(round(window * POSE_RATE)) + 1
        missing = 0
        for seg in segments:
            pt = np.sort(np.asarray(samples[seg["namespace"]][2], dtype=float))
            for t0 in seg["starts"]:
                have = int(np.searchsorted(pt, t0 + STAMP_TOLERANCE, side="right")
                           - np.searchsorted(pt, t0 - window - STAMP_TOLERANCE, side="left"))
                missing += max(0, per_window - have)
        return missing

    @staticmethod
    def _load_samples(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if not path.is_file():
            raise SuiteError(f"the estimator saved no samples ({path.name} missing)")
        estimator = UncertaintyEstimator()
        estimator.load_state(path)
        return estimator.arrays()

    @staticmethod
    def _wait_for_poses(statuses: Mapping[str, LatestMessage], timeout: float = 60.0) -> None:
        """Until every simulator's estimator reports poses on its ~/status."""
        deadline = time.monotonic() + timeout
        for ns, status in statuses.items():
            while status_counts(status.message).get("n_poses", 0) == 0:
                if time.monotonic() > deadline:
                    raise SuiteError(f"/{ns}/uncertainty_estimator received no tool_pose within {timeout:.0f} s")
                time.sleep(0.02)

    @staticmethod
    def _settled_offsets(context: Context, statuses: Mapping[str, LatestMessage], quiet: float = 1.0,
                         timeout: float = 60.0) -> dict[str, int]:
        """Per simulator: its estimator's pose count minus the recorder's, once neither has
        changed for ``quiet`` s (the simulators paused); zeros when nothing records."""
        if not context.recorded():
            return {ns: 0 for ns in statuses}
        last, since, deadline = None, time.monotonic(), time.monotonic() + timeout
        while True:
            now = tuple((status_counts(status.message).get("n_poses", 0),
                         context.recorded().get(f"/{ns}/tool_pose", 0)) for ns, status in statuses.items())
            if now != last:
                last, since = now, time.monotonic()
            elif time.monotonic() - since >= quiet:
                return {ns: e - r for ns, (e, r) in zip(statuses, now)}
            if time.monotonic() > deadline:
                raise SuiteError(f"the pose counts of the estimators and the recorder did not settle within {timeout:.0f} s")
            time.sleep(0.05)

    @staticmethod
    def _in_window(times: Any, seg: Mapping[str, Any]) -> int:
        """How many of ``times`` [s] lie in the star's window (reset, end], in integer nanoseconds."""
        t = np.round(np.asarray(times, dtype=float) * 1e9).astype(np.int64)
        base, end = int(round(seg["t_base"] * 1e9)), int(round(seg["t_end"] * 1e9))
        return int(((t > base) & (t <= end)).sum())

    @staticmethod
    def merged_estimate(samples: Mapping[str, tuple], segments: Sequence[Mapping[str, Any]], config: Any
                        ) -> tuple[Any, list, Any]:
        """(estimate, runs in line order, crossing data) of every star, each cut from its own simulator's samples."""
        keyed, rejected = [], []
        for seg in segments:
            ct, cv, pt, pp = samples[seg["namespace"]]
            k, r = segment_runs(Segment(seg["t_base"], seg["t_end"], tuple(seg["starts"]), tuple(seg["keys"])),
                                ct, cv, pt, pp, config)
            keyed += k
            rejected += r
        # commands counted inside the stars' windows only: what a simulator published before its first
        # star (it ran as fast as it could while the suite started) depends on wall time, not on the
        # seed; poses: those of the runs that reach the first circle (an estimator drops the ones no
        # such run can use, a bag keeps them)
        n_commands = sum(ControlStep._in_window(samples[seg["namespace"]][0], seg) for seg in segments)
        n_poses = sum(run.n_stationary + run.times.size for _, run in keyed if run.length >= config.circle_spacing)
        try:
            estimate = fit_runs(keyed, rejected, config, n_commands=n_commands, n_poses=n_poses)
        except EstimationError as error:
            raise SuiteError(f"the estimate could not be made: {error}") from None
        runs = [run for _, run in sorted(keyed, key=lambda kr: kr[0])]
        data = UncertaintyEstimator(config).crossing_data(RunSet(runs=runs, rejected=[]))[0]
        return estimate, runs, data

    def _publish(self, context: Context, estimate: Any) -> None:
        """The merged estimate on /uncertainty/estimate (latched), as the estimator node would."""
        if getattr(self, "_estimate_pub", None) is None:
            self._estimate_pub = context.node.create_publisher(DiagnosticArray, "/uncertainty/estimate", LATCHED)
        level = DiagnosticStatus.WARN if estimate.model_accepted is False else DiagnosticStatus.OK
        status = DiagnosticStatus(level=level, name=STATUS_NAME, message=estimate.summary(), hardware_id="puma560",
                                  values=[KeyValue(key=k, value=v) for k, v in estimate_key_values(estimate)])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = context.node.get_clock().now().to_msg()
        self._estimate_pub.publish(msg)

    # ------------------------------------------------------------------ figures and the bag
    def figures(self, context: Context, values: Mapping[str, str], results: Mapping[str, Any], runs: list,
                data: Any, estimate: Any) -> dict[str, str]:
        figures = {"variance vs distance (cf. paper Fig. 4)": context.relative(
            plot_chi_square_variances(results.get("chi_square", []), context.figures_dir / "control_variance.png"))}
        try:
            folder = context.figures_dir / "control"
            folder.mkdir(parents=True, exist_ok=True)
            paths = control_figures(runs, data, estimate, folder)
            for key, path in paths.items():
                figures[FIGURE_TITLES.get(key, key)] = context.relative(path)
        except Exception as failure:  # figures must not lose the numbers
            context.log(f"control figures failed: {failure}")
        return figures

    def offline_check(self, work: Path, entry: dict[str, Any], nodes: Mapping[str, Any], log: Any) -> None:
        """The same merged estimate from the bag's /sim_<i>/cmd_vel and /sim_<i>/tool_pose."""
        segments = (entry["results"].get("timing") or {}).get("segments") or entry["results"].get("segments") or []
        spaces = sorted({s["namespace"] for s in segments})
        topics = [f"/{ns}/{t}" for ns in spaces for t in ("cmd_vel", "tool_pose")]
        streams: dict[str, list[list]] = {ns: [[], [], [], []] for ns in spaces}
        for topic, _, t_ns, msg in read_messages(work / "bag", topics):
            ns, kind = topic.strip("/").split("/", 1)
            if kind == "cmd_vel":
                t, v = command_numbers(msg, t_ns)
                streams[ns][0].append(t)
                streams[ns][1].append(v)
            else:
                t, p = pose_numbers(msg, t_ns)
                streams[ns][2].append(t)
                streams[ns][3].append(p)
        samples = {ns: (np.array(a), np.array(b).reshape(-1, 3), np.array(c), np.array(d).reshape(-1, 3))
                   for ns, (a, b, c, d) in streams.items()}
        config = estimator_config((nodes.get(f"{spaces[0]}/uncertainty_estimator") or {}).get("parameters") or {})
        estimate, _, _ = self.merged_estimate(samples, segments, config)
        entry["results"]["offline_from_bag"] = {
            "sigma_c": estimate.sigma_c, "sigma_m": estimate.sigma_m,
            "sigma_c_interval": list(estimate.sigma_c_interval), "sigma_m_interval": list(estimate.sigma_m_interval),
            "n_commands": estimate.n_commands, "n_poses": estimate.n_poses}
        details = entry["results"].setdefault("details", {})
        details["offline from bag: sigma_c"] = estimate.sigma_c
        details["offline from bag: sigma_m"] = estimate.sigma_m
        log(f"offline estimate from the bag: {estimate.summary()}")


FIGURE_TITLES = {"fig2_paths": "observed paths of one star of runs (cf. paper Fig. 2)",
                 "fig3_histogram": "displacements at the last circle (cf. paper Fig. 3)",
                 "fig4_variances": "variance vs distance with the fits of eq. 4 (cf. paper Fig. 4)",
                 "fig5_confidence": "chi-square confidence per distance (cf. paper Fig. 5)"}


__all__ = ["ControlStep", "namespaces", "star_seed", "stars"]


class _Links:
    """Per simulator namespace: its control client, its estimator's fit service and status.  Long-lived:
    a response to a client created just before its call can be lost while the server has not matched it."""

    def __init__(self, context: Context, spaces: Sequence[str]) -> None:
        self.node = context.node
        self.clients = {ns: ControlUncertaintyClient(
            context.node, sim_name=f"{ns}/puma_sim", cmd_vel_topic=f"/{ns}/cmd_vel", spin=time.sleep)
            for ns in spaces}
        self.fitters = {ns: context.node.create_client(Trigger, f"/{ns}/uncertainty_estimator/fit") for ns in spaces}
        self.statuses = {ns: LatestMessage(context.node, DiagnosticArray, f"/{ns}/uncertainty_estimator/status",
                                           LATCHED) for ns in spaces}

    def close(self) -> None:
        for ns, client in self.clients.items():
            client.close()
            self.node.destroy_client(self.fitters[ns])
            self.statuses[ns].close()


def _drive_stars(context: Context, protocol: Any, lines: Sequence[Any], links: _Links,
                 offsets: Mapping[str, int]) -> tuple[list[Any], list[dict[str, Any]]]:
    """The stars of ``lines`` on one thread per simulator, each taking the next star when free;
    (commanded lines, segments)."""
    work: queue.Queue = queue.Queue()
    for star in stars(lines):
        work.put(star)
    segments: list[dict[str, Any]] = []
    commanded: list[Any] = []
    lock = threading.Lock()
    errors: list[BaseException] = []

    def keep_up(ns: str) -> None:
        """The simulator paused until the recorder is at most RECORDER_LAG poses behind its
        estimator: in fast mode it publishes faster than a recorder of every topic can write
        on two cores, and a reliable KEEP_LAST writer drops what a reader has not taken once
        its history (SENSOR_STREAM's depth) is full."""
        links.clients[ns].set_paused(True)
        received = status_counts(links.statuses[ns].message).get("n_poses", 0)
        context.wait_recorded({f"/{ns}/tool_pose": received - offsets[ns] - RECORDER_LAG})

    def worker(index: int, ns: str) -> None:
        client = links.clients[ns]
        try:
            while not errors:
                try:
                    star = work.get_nowait()
                except queue.Empty:
                    return
                seed = star_seed(context.seed, star[0].place_index, star[0].repetition)
                done = client.run_segment(star, protocol, reset=True, seed=seed,
                                          progress=lambda k: context.progress.advance(k))
                keep_up(ns)
                with lock:
                    commanded.extend(done)
                    segments.append({"sim": index, "namespace": ns, "seed": seed,
                                     "t_base": client.last_segment_base,
                                     "t_end": done[-1].t_end + client.grid,
                                     "starts": [c.t_start for c in done],
                                     "keys": [c.line.index for c in done]})
        except BaseException as error:  # noqa: BLE001 - reported by the step
            errors.append(error)

    threads = [threading.Thread(target=worker, args=(i, ns), name=f"control-{ns}", daemon=True)
               for i, ns in enumerate(links.clients)]
    for thread in threads:
        thread.start()
    for thread in threads:
        while thread.is_alive():
            thread.join(timeout=0.2)
    if errors:
        raise errors[0]
    return commanded, segments
