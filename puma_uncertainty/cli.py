"""``puma-uncertainty``: run the paper's experiments, estimate offline, record, report.

Subcommands (``--help`` on each):
  run                  the whole suite: nodes, recorder, control -> estimate -> velocity profile ->
                       peg-in-hole; figures, bag, results.json and report into --out
  experiment NAME      one experiment (control | velocity-profile | peg-in-hole), same machinery
  estimate --bag PATH  sigma_c, sigma_m from the commands and poses of any bag
  record --out PATH    record topics into a bag until Ctrl-C / SIGTERM
  report RESULTS_DIR   rebuild report.md / report.html from results.json
  campaign SPEC        a validation campaign on Dask (config/campaigns/*.yaml)

Exit codes: 0 success, 1 the work failed (an experiment, a node, the estimate), 2 bad input
(usage, paths, topics), 130 interrupted.  Errors are one line on stderr.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import yaml

from puma_uncertainty import __version__
from puma_uncertainty.campaigns.command import add_parser as add_campaign_parser
from puma_uncertainty.campaigns.command import run_command
from puma_uncertainty.campaigns.spec import SpecError
from puma_uncertainty.estimation import offline
from puma_uncertainty.estimation.estimator import EstimationError
from puma_uncertainty.estimation.settings import SETTINGS, estimator_config
from puma_uncertainty.report.report import ReportError, write_report
from puma_uncertainty.suite.options import DEFAULT_OPTIONS, FULL_OPTIONS, SMALL_OPTIONS, STEP_NAMES
from puma_uncertainty.suite.results import default_out_dir, jsonable, summary_table

PROG = "puma-uncertainty"
EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 1, 2, 130


class UsageError(Exception):
    """Bad input: one line on stderr, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is one ``--help`` away)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _number(convert: Callable[[str], Any], kind: str, ok: Callable[[Any], bool], requirement: str,
            prefix: str = "") -> Callable[[str], Any]:
    """An argparse ``type``: ``convert(text)``, refused unless ``ok(value)``, with one-line reasons."""
    def parse(text: str) -> Any:
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{prefix}{text!r} is not {kind}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"{prefix}{text!r} {requirement}")
        return value
    return parse


_positive_int = _number(int, "an integer", lambda v: v >= 1, "must be at least 1")
_non_negative_int = _number(int, "an integer", lambda v: v >= 0, "must be at least 0")
_positive_float = _number(float, "a number", lambda v: 0 < v < math.inf, "must be positive and finite")
_non_negative_float = _number(float, "a number", lambda v: 0 <= v < math.inf, "must be finite and >= 0")
_sims = _number(int, "an integer", lambda v: v >= 1, "must be at least 1", prefix="the number of simulators ")


def _node_param(text: str) -> tuple[str, str, Any]:
    """``NODE:NAME=VALUE`` (VALUE parsed as YAML: numbers, booleans, lists)."""
    node, sep, rest = text.partition(":")
    name, eq, value = rest.partition("=")
    if not sep or not eq or not node or not name:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NODE:NAME=VALUE, e.g. puma_sim:sigma_c=0.001")
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError:
        parsed = value
    return node, name, parsed


def _add_suite_options(parser: argparse.ArgumentParser) -> None:
    D, FULL = DEFAULT_OPTIONS, FULL_OPTIONS
    parser.add_argument("--out", type=Path, default=None,
                        help="results directory to create (default: results/<UTC timestamp>/)")
    parser.add_argument("--seed", type=int, default=D["seed"], help=f"master seed (default {D['seed']})")
    parser.add_argument("--small", action="store_true",
                        help="small sizes for a quick check (8 directions, 1 place, 2 runs, a few trials)")
    parser.add_argument("--full", action="store_true",
                        help=f"the full validation: {FULL['velocity_profile_in_process_trials']:,} in-process trials "
                        f"per plan instead of {D['velocity_profile_in_process_trials']} (3 standard errors of a row "
                        f"then at most 0.047 instead of 0.087); more: puma-uncertainty campaign")
    sizes = parser.add_argument_group("sizes (default: the paper's 720 control lines, 30 puma_sim trials "
                                      "per velocity-profile planner and for the peg-in-hole)")
    sizes.add_argument("--directions", type=_positive_int, help=f"line directions (default {D['directions']})")
    sizes.add_argument("--places", type=_positive_int, help=f"workspace places (default {D['places']})")
    sizes.add_argument("--runs", type=_positive_int, help=f"runs per direction and place (default {D['runs']})")
    sizes.add_argument("--line-length", type=_positive_float, dest="line_length_m",
                       help="commanded line length [m] (default: the protocol's 0.132 m, just over 5 in)")
    sizes.add_argument("--velocity-profile-trials", type=_positive_int,
                       help=f"puma_sim trials per velocity-profile planner "
                       f"(default {D['velocity_profile_trials']})")
    sizes.add_argument("--peg-in-hole-trials", type=_positive_int,
                       help=f"peg-in-hole 2-D trials (core level, fast) per plan (default {D['peg_in_hole_trials']})")
    sizes.add_argument("--peg-in-hole-sim-trials", type=_non_negative_int,
                       help=f"peg-in-hole trials in puma_sim (default {D['peg_in_hole_sim_trials']}; 0: none)")
    sizes.add_argument("--velocity-profile-in-process-trials", type=_non_negative_int,
                       help=f"trials per velocity-profile planner in process (pybullet on Dask workers; default "
                       f"{D['velocity_profile_in_process_trials']}; 0: none)")
    sizes.add_argument("--peg-in-hole-in-process-trials", type=_non_negative_int,
                       help=f"trials per peg-in-hole plan in process (pybullet on Dask workers; default "
                       f"{D['peg_in_hole_in_process_trials']}; 0: none)")
    sizes.add_argument("--workers", type=_positive_int,
                       help=f"local Dask worker processes for the in-process trials (default: the cores this "
                       f"process may use, {D['workers']})")
    sizes.add_argument("--scheduler", metavar="ADDR", default=None,
                       help="run the in-process trials on this Dask scheduler's workers (tcp://HOST:PORT, "
                       "e.g. a cluster over several machines) instead of local ones")
    sizes.add_argument("--peg-in-hole-samples", type=_positive_int,
                       help=f"Monte-Carlo points of eq. 13 (default {D['peg_in_hole_samples']})")
    parser.add_argument("--real-time-factor", type=_non_negative_float, default=None,
                        help=f"simulated seconds per wall second, 0 = as fast as possible (default "
                        f"{D['real_time_factor']:g})")
    parser.add_argument("--sims", type=_sims, default=D["sims"], metavar="N",
                        help=f"simulators (sim_0 ... sim_<N-1>) the control experiment's stars are spread over "
                        f"(default: the cores this process may use, {D['sims']}); the numbers do not depend on N")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default=D["storage"],
                        help="bag storage (default mcap)")
    parser.add_argument("--no-record", action="store_true", help="do not record a bag")
    parser.add_argument("--no-progress", action="store_true", help="plain progress lines instead of bars")
    parser.add_argument("-p", "--param", action="append", type=_node_param, default=[], metavar="NODE:NAME=VALUE",
                        help="override a node parameter (repeatable), e.g. -p puma_sim:seed=7")
    parser.add_argument("--ready-timeout", type=_positive_float, default=120.0,
                        help="seconds to wait for each node to come up (default 120)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Timcenko & Allen (1992) uncertainty models on a simulated "
                     "PUMA-560: experiments, offline estimation, recording, reports.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser, required=True)

    run = sub.add_parser("run", help="run every experiment end to end",
                         description="Start puma_sim, uncertainty_estimator, planner and the recorder, run the "
                         "control-uncertainty, velocity-profile and peg-in-hole experiments, write figures, "
                         "bag, results.json and report into --out.")
    _add_suite_options(run)

    exp = sub.add_parser("experiment", help="run one experiment",
                         description="Run one experiment with the same machinery as 'run'.")
    exp.add_argument("name", choices=STEP_NAMES, help="the experiment")
    _add_suite_options(exp)

    est = sub.add_parser("estimate", help="estimate sigma_c and sigma_m from a bag",
                         description="Offline estimation of sigma_c [m] and sigma_m [m^(1/2)] from the "
                         "commands and measured tool positions of a rosbag2 (MCAP, sqlite3) or ROS 1 bag.")
    _add_estimate_options(est)

    rec = sub.add_parser("record", help="record topics into a bag until stopped",
                         description="Record topics (all discovered ones by default) into a new rosbag2 "
                         "bag until Ctrl-C or SIGTERM, which finish the bag.")
    rec.add_argument("--out", type=Path, required=True, help="bag directory to create")
    rec.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="storage (default mcap)")
    rec.add_argument("--discovery-period", type=_positive_float, default=1.0,
                     help="seconds between searches for new topics (default 1)")
    rec.add_argument("topics", nargs="*", metavar="TOPIC", help="topics to record (default: all)")

    rep = sub.add_parser("report", help="rebuild the report of a results directory",
                         description="Write report.md and report.html from RESULTS_DIR/results.json.")
    rep.add_argument("results_dir", type=Path, metavar="RESULTS_DIR")

    add_campaign_parser(sub, _positive_int, _positive_float)
    return parser


# -- subcommands ---------------------------------------------------------------------------------
def _suite_options(args: argparse.Namespace) -> dict[str, Any]:
    options = dict(DEFAULT_OPTIONS)
    if args.small and args.full:
        raise UsageError("--small and --full contradict each other: give one")
    if args.small:
        options.update(SMALL_OPTIONS)
    if args.full:
        options.update(FULL_OPTIONS)
    for key in ("directions", "places", "runs", "line_length_m", "velocity_profile_trials",
                "peg_in_hole_trials", "peg_in_hole_samples", "peg_in_hole_sim_trials", "real_time_factor",
                "velocity_profile_in_process_trials", "peg_in_hole_in_process_trials", "workers", "scheduler"):
        value = getattr(args, key)
        if value is None:
            continue
        if args.full and key in FULL_OPTIONS and value != FULL_OPTIONS[key]:
            flag = "--" + key.replace("_", "-")
            raise UsageError(f"--full runs {FULL_OPTIONS[key]} in-process trials per plan, {flag} {value} "
                             f"contradicts it: give one or the other")
        options[key] = value
    if options["scheduler"] is not None and not str(options["scheduler"]).startswith("tcp://"):
        raise UsageError(f"--scheduler {options['scheduler']!r}: expected tcp://HOST:PORT")
    options.update(seed=args.seed, storage=args.storage, record=not args.no_record, sims=args.sims)
    return options


def _run_suite(args: argparse.Namespace, names: Sequence[str], argv: Sequence[str]) -> int:
    # rclpy (and 1.6 s of start-up): the suite is ROS; --help and the other subcommands stay ROS-free
    from puma_uncertainty.suite.runner import Suite, SuiteConfig, SuiteError, resolve_steps

    out = args.out if args.out is not None else default_out_dir()
    node_parameters: dict[str, dict[str, Any]] = {}
    for node, name, value in args.param:
        node_parameters.setdefault(node, {})[name] = value
    try:
        steps = resolve_steps(names)
    except ValueError as error:
        raise UsageError(str(error)) from None
    config = SuiteConfig(out=out, steps=steps, options=_suite_options(args), node_parameters=node_parameters,
                         progress=not args.no_progress, ready_timeout=args.ready_timeout,
                         command=[PROG, *argv])
    try:
        final, data = Suite(config).run()  # a bad --out is refused before anything starts
    except SuiteError as error:
        raise UsageError(str(error)) from None
    print(summary_table(data))
    if data["complete"]:
        print(f"results: {final}")
        return 0
    print(f"{PROG}: error: {data['error']}; partial results in {final}", file=sys.stderr)
    return EXIT_INTERRUPTED if data["error"] and data["error"].startswith("interrupted") else EXIT_FAILED


ESTIMATE_REST_DETECTION = "data"
"""A robot's bag: rest and motion found from the data (the suite's own streams keep the config's default)."""


def _setting(row: Any) -> Callable[[str], Any]:
    """An argparse ``type`` for an estimator setting's row: its default's type, refused with the
    row's reason (range, choices, rule)."""
    convert = type(row.default)

    def parse(text: str) -> Any:
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if convert is int else 'a number'}"
                                             ) from None
        reason = row.validate(value)
        if reason is not None:
            raise argparse.ArgumentTypeError(reason)
        return value
    return parse


def _add_estimate_options(est: argparse.ArgumentParser) -> None:
    est.add_argument("--bag", type=Path, required=True, help="bag directory, .mcap / .db3 file or ROS 1 .bag")
    est.add_argument("--command-topic", default=None, help="commands, TwistStamped or Twist (default: the one "
                     "topic of such a type)")
    est.add_argument("--pose-topic", default=None, help="measured tool positions: PoseWithCovarianceStamped, "
                     "PoseStamped, Odometry, /tf (TFMessage) or JointState with --urdf (default: found by type)")
    est.add_argument("--frame", default="", help="frame of the commands and poses (others are left out), the "
                     "root of the /tf chain (default: any; base_link for /tf)")
    est.add_argument("--tool-frame", default="tool0", help="tool frame in /tf, tool link for --urdf (default tool0)")
    est.add_argument("--urdf", default="", help="URDF (or known arm name) for JointState poses")
    for row in SETTINGS:   # every estimator setting, from the node's parameter rows
        value = ESTIMATE_REST_DETECTION if row.name == "rest_detection" else row.default
        est.add_argument("--" + row.name.replace("_", "-"), dest=row.name, type=_setting(row), default=value,
                         help=f"{row.description} (default {value})")
    est.add_argument("--skip-invalid", action="store_true", help="leave NaN/inf samples out instead of failing")
    est.add_argument("--figures", type=Path, default=None, metavar="DIR",
                     help="write the paper's Figs 2-5 for these data into DIR")
    est.add_argument("--report", type=Path, default=None, metavar="FILE", help="write a short report (Markdown)")
    est.add_argument("--json", action="store_true", help="print the estimate as JSON")


def _estimate(args: argparse.Namespace) -> int:
    try:
        config = estimator_config({row.name: getattr(args, row.name) for row in SETTINGS})
        inputs = offline.InputOptions(frame=args.frame, tool_frame=args.tool_frame, urdf=args.urdf)
        result = offline.run_bag(args.bag, command_topic=args.command_topic, pose_topic=args.pose_topic,
                                 config=config, skip_invalid=args.skip_invalid, inputs=inputs)
    except EstimationError as error:  # the data do not allow a fit
        print(f"{PROG}: error: cannot estimate: {error}", file=sys.stderr)
        return EXIT_FAILED
    except (FileNotFoundError, ValueError) as error:  # wrong types, empty topics, bad numbers
        raise UsageError(str(error)) from None
    if args.figures is not None:
        # matplotlib (1.2-1.3 s of start-up): only --figures draws
        from puma_uncertainty.figures.control import control_figures

        runs = result.estimator.runs()
        control_figures(runs.runs, result.estimator.crossing_data(runs)[0], result.estimate, args.figures)
    if args.report is not None:
        args.report.write_text(offline.report_text(args.bag, result))
    if args.json:
        print(json.dumps(jsonable(result.estimate.to_dict()), indent=2))
    else:
        print(result.estimate.summary())
        rejected = result.estimate.rejected_reasons
        if rejected:
            print("runs rejected, by rule: " + ", ".join(f"{why}: {n}" for why, n in sorted(rejected.items())))
    return 0


def _record(args: argparse.Namespace) -> int:
    out = args.out.expanduser().absolute()
    if out.exists():
        raise UsageError(f"bag path {str(out)!r} exists already: not overwriting")
    if not out.parent.is_dir():
        raise UsageError(f"bag path {str(out)!r}: parent directory does not exist")
    if not os.access(out.parent, os.W_OK):
        raise UsageError(f"bag path {str(out)!r}: parent directory is not writable")
    from puma_uncertainty.nodes.recorder import main as recorder_main  # rclpy: the one ROS subcommand here

    ros_args = [PROG, "--ros-args", "-p", f"output:={out}", "-p", f"storage:={args.storage}",
                "-p", f"discovery_period:={args.discovery_period}"]
    if args.topics:
        ros_args += ["-p", "topics:=[" + ",".join(args.topics) + "]"]
    return recorder_main(ros_args)


def _report(args: argparse.Namespace) -> int:
    try:
        md, html = write_report(args.results_dir)
    except (FileNotFoundError, ReportError) as error:
        raise UsageError(str(error)) from None
    print(f"{md}\n{html}")
    return 0


def _campaign(args: argparse.Namespace) -> int:
    try:
        return run_command(args)
    except SpecError as error:
        raise UsageError(str(error)) from None


def main(argv: Sequence[str] | None = None) -> int:
    arguments = list(sys.argv[1:] if argv is None else argv)
    if arguments and arguments[0] == "--ros-args":  # `ros2 run` with remappings only
        arguments = []
    parser = build_parser()
    args = parser.parse_args(arguments)
    try:
        if args.command == "run":
            return _run_suite(args, STEP_NAMES, arguments)
        if args.command == "experiment":
            return _run_suite(args, [args.name], arguments)
        if args.command == "estimate":
            return _estimate(args)
        if args.command == "record":
            return _record(args)
        if args.command == "report":
            return _report(args)
        if args.command == "campaign":
            return _campaign(args)
    except UsageError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    parser.error(f"unknown command {args.command!r}")


if __name__ == "__main__":
    sys.exit(main())
