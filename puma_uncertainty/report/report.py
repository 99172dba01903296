"""report.md and report.html of a results directory, both from ``results.json``.

The Markdown is the content; the HTML is rendered from the same Markdown by markdown-it-py
(CommonMark with GFM tables, raw HTML off) in the page template of :func:`markdown_to_html`.

What each experiment's ``results`` may hold (all optional, written by the suite's steps):
  * ``sigma_c`` / ``sigma_m``: ``{"injected", "estimate", "ci": [lo, hi]}`` [m] / [m^(1/2)];
  * ``chi_square``: rows ``{"length_m", "points", "variance", "predicted_variance", "statistic", "dof",
    "p_value", "confidence_level", "verdict"}`` (one per crossing circle);
  * ``planners``: rows ``{"name", "predicted", "trials", "successes", "measured", "ci"}``; velocity-profile
    rows also ``"start_in_contact"`` (trials that started in contact) and ``"predicted_start_in_contact"``;
  * ``side_by_side``: rows ``{"name", "trials", "successes", "predicted", "predicted_se", "measured",
    "measured_se", "z", "agrees"}`` (+ ``binomial_p``): predictions with their own standard errors;
  * ``sweep``: velocity-profile sweep rows ``{"tau_max", "f_max", "sigma_w0", "optimised", "upper_bound",
    "step_by_step", "constant", "brake"}`` (``velocity_profile.sweep.SweepRow``);
  * ``details``: flat ``{name: value}`` shown as a table; other scalar keys are shown there too;
  * ``timing``: wall-clock figures and bookkeeping (absolute simulation times), not results: they
    differ between runs of one seed; its scalars are shown in a "Timing" table of their own.
The paper's own figures are not available; its stated numbers stand beside ours.
"""
from __future__ import annotations

import html
import json
import math
import os
import re
from pathlib import Path
from typing import Any

from markdown_it import MarkdownIt

RESULTS_FILE = "results.json"
INCH = 0.0254

# What the paper states for each experiment (its images are not available).
PAPER = {
    "control": [
        "Setup: a mouse in the PUMA-560's gripper above a 6 x 8 in pad; straight xy lines in 16 "
        "directions (pi/8 apart), about 5 in long, at 3 places (inner, middle, outer workspace), "
        "15 runs each: 720 lines; displacements measured where the path crosses circles at 1 in steps.",
        "Figure 3: histogram of the radial displacements at 5 in, 240 points (15 runs x 16 points), "
        "0.005 in buckets: Gaussian rather than uniform.",
        "Figure 4: measured variance vs distance with the least-squares fit of eq. 4, "
        "var = sigma^c + sigma^m^2 (q_t - q_0) (the paper's sigma^c is a variance).",
        "Figure 5: chi-square confidence levels per distance: 'significant in two cases (2in and 5in) "
        "and insignificant in all other cases with a confidence level of 0.9'; largest difference at 3.5 in.",
        "Quantisation: 900 x 1152 pixels over 6 x 8 in, pixel 0.007 in (1.778e-4 m), "
        "average discretisation error 0.0035 in.",
    ],
    "velocity-profile": [
        "Task: move down until impact, then exert a force; success S = TT and F with "
        "Psi{F} = 1 - Psi{IM}(1 - Psi{F|IM}); limits tau_max (time to impact) and f_max (impact force).",
        "Figure 6: success-probability map over (position, velocity), dark = low; the planned "
        "profile avoids the dark regions.",
        "Figure 7: the profile recorded on a PUMA-560 with wrist sensor: high (negative, downward) "
        "speed where the obstacle is unlikely, slowing down before the expected contact. "
        "No success rates are reported.",
    ],
    "peg-in-hole": [
        "Figure 8: 2-D configuration space with a polygonal obstacle; goal: stick on edge G. "
        "Start A, intermediate B, C, D from three successive direction optimisations (AB, BC, CD).",
        "Parameters: 200 Monte-Carlo points (eq. 13), sigma = 0.1 (initial std), sigma^m = 0.03 "
        "(sigma_m = sqrt(0.03) here), v = 1, dt = 1; direction by Newton's method on dPsi/dphi. "
        "No success rates are reported.",
    ],
}

TITLES = {
    "control": "Control uncertainty: estimating sigma_c and sigma_m",
    "velocity-profile": "Velocity profile under time and impact-force limits",
    "peg-in-hole": "Peg-in-hole direction planning",
}


class ReportError(ValueError):
    """The results directory cannot be reported on."""


# -- numbers -------------------------------------------------------------------------------------
def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    low = 0.0 if successes <= 0 else max(0.0, centre - half)
    high = 1.0 if successes >= trials else min(1.0, centre + half)
    return (low, high)


def fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if value != 0 and (abs(value) < 1e-3 or abs(value) >= 1e5):
            return f"{value:.{digits - 1}e}"
        return f"{value:.{digits}g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(fmt(v, digits) for v in value) + "]"
    return str(value).replace("|", "\\|").replace("\n", " ")


def _code(value: Any) -> str:
    """``value`` as a code span outside a table: verbatim, as a code span has no backslash escapes
    (in a table cell, :func:`fmt`'s ``\\|`` is the table's own escape)."""
    text = str(value).replace("\n", " ")
    fence = "`" * (max(map(len, re.findall("`+", text)), default=0) + 1)
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"


def _interval(ci: Any) -> str:
    if isinstance(ci, (list, tuple)) and len(ci) == 2:
        return f"[{fmt(ci[0])}, {fmt(ci[1])}]"
    return "–"


def _table(header: list[str], rows: list[list[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(cell if isinstance(cell, str) else fmt(cell) for cell in row) + " |")
    return lines + [""]


# -- sections ------------------------------------------------------------------------------------
def _sigma_rows(results: dict[str, Any]) -> list[list[Any]]:
    rows = []
    for key, unit in (("sigma_c", "m"), ("sigma_m", "m^(1/2)")):
        item = results.get(key)
        if not isinstance(item, dict):
            continue
        injected, estimate, ci = item.get("injected"), item.get("estimate"), item.get("ci")
        inside = "–"
        if isinstance(ci, (list, tuple)) and len(ci) == 2 and isinstance(injected, (int, float)):
            inside = "yes" if ci[0] <= injected <= ci[1] else "**no**"
        rows.append([f"`{key}` [{unit}]", fmt(injected), fmt(estimate), _interval(ci), inside])
    return rows


def _chi_rows(results: dict[str, Any]) -> list[list[Any]]:
    rows = []
    for row in results.get("chi_square") or []:
        length = row.get("length_m")
        inches = f"{fmt(length)} ({length / INCH:.2f} in)" if isinstance(length, (int, float)) else "–"
        rows.append([inches, fmt(row.get("points")), fmt(row.get("variance")), fmt(row.get("predicted_variance")),
                     fmt(row.get("statistic")), fmt(row.get("dof")), fmt(row.get("p_value")),
                     fmt(row.get("confidence_level")), fmt(row.get("verdict"))])
    return rows


def detectable(predicted: Any, trials: Any) -> float | None:
    """The smallest difference from ``predicted`` that ``trials`` binomial trials detect: 3 standard
    errors, 3 sqrt(p (1 - p) / n) (None without the numbers)."""
    if not (isinstance(predicted, (int, float)) and isinstance(trials, int) and trials > 0):
        return None
    p = min(max(float(predicted), 0.0), 1.0)
    return 3.0 * math.sqrt(p * (1.0 - p) / trials)


def _planner_rows(results: dict[str, Any]) -> list[list[Any]]:
    rows = []
    for row in results.get("planners") or []:
        trials, successes = row.get("trials"), row.get("successes")
        measured = row.get("measured")
        ci = row.get("ci")
        if isinstance(trials, int) and isinstance(successes, int) and trials > 0:
            measured = successes / trials if measured is None else measured
            ci = ci or list(wilson_interval(successes, trials))
        predicted = row.get("predicted")
        agree = "–"
        if isinstance(predicted, (int, float)) and isinstance(ci, (list, tuple)) and len(ci) == 2:
            agree = "yes" if ci[0] <= predicted <= ci[1] else "**no**"
        rows.append([fmt(row.get("name")), fmt(predicted), fmt(trials), fmt(successes), fmt(measured),
                     _interval(ci), fmt(detectable(predicted, trials), 2), agree])
    return rows


def _side_by_side_rows(results: dict[str, Any]) -> list[list[Any]]:
    rows = []
    for row in results.get("side_by_side") or []:
        p = row.get("binomial_p")
        if p is None:   # two estimates: 3 standard errors of their difference
            se_p, se_m = row.get("predicted_se"), row.get("measured_se")
            detect = 3.0 * math.hypot(se_p, se_m) if isinstance(se_p, float) and isinstance(se_m, float) else None
        else:           # trials against a prediction: the binomial test's 3 standard errors
            detect = detectable(row.get("predicted"), row.get("trials"))
        rows.append([fmt(row.get("name")), fmt(row.get("trials")), fmt(row.get("successes")),
                     f"{fmt(row.get('predicted'))} ± {fmt(row.get('predicted_se'), 2)}",
                     f"{fmt(row.get('measured'))} ± {fmt(row.get('measured_se'), 2)}",
                     fmt(row.get("z"), 3) if p is None else f"{fmt(row.get('z'), 3)} (binomial p {fmt(p, 3)})",
                     fmt(detect, 2), "yes" if row.get("agrees") else "**no**"])
    return rows


def _start_in_contact_rows(results: dict[str, Any]) -> list[list[Any]]:
    """Velocity profile: trials that started in contact (the surface behind the start) beside P(s_c <= 0)."""
    rows = []
    for row in results.get("planners") or []:
        if "start_in_contact" in row:
            trials, k = row.get("trials"), row.get("start_in_contact")
            rate = k / trials if isinstance(trials, int) and trials > 0 and isinstance(k, int) else None
            rows.append([fmt(row.get("name")), fmt(row.get("predicted_start_in_contact")), fmt(k), fmt(rate)])
    return rows


def _sweep_rows(results: dict[str, Any]) -> list[list[Any]]:
    """Velocity-profile sweep: Psi{S} of the optimiser, its bound and the baselines per scenario."""
    rows = []
    for r in results.get("sweep") or []:
        best = max(r["step_by_step"], r["constant"], r["brake"])
        rows.append([fmt(r["tau_max"]), fmt(r["f_max"]), fmt(r["sigma_w0"]), fmt(r["optimised"]),
                     fmt(r["upper_bound"]), fmt(r["step_by_step"]), fmt(r["constant"]), fmt(r["brake"]),
                     f"{r['optimised'] - best:+.1e}"])
    return rows


def _details(results: dict[str, Any]) -> list[list[Any]]:
    known = {"sigma_c", "sigma_m", "chi_square", "planners", "side_by_side", "details", "figures"}
    flat = dict(results.get("details") or {})
    for key, value in results.items():
        if key not in known and (value is None or isinstance(value, (int, float, str, bool))):
            flat.setdefault(key, value)
        elif key not in known and isinstance(value, list) and len(value) <= 8 \
                and all(isinstance(v, (int, float)) for v in value):
            flat.setdefault(key, value)
    return [[f"`{fmt(k)}`", fmt(v)] for k, v in flat.items()]  # fmt: a "|" of a key is the table's "\|"


def _beside_the_paper(name: str, results: dict[str, Any]) -> list[list[Any]]:
    """Rows (quantity, the paper's number, ours) where both exist."""
    details = results.get("details") or {}
    if name == "control":
        chi = results.get("chi_square") or []
        tested = [r for r in chi if r.get("verdict") in ("accept", "reject")]
        last = max(chi, key=lambda r: r.get("length_m") or 0.0) if chi else {}
        return [
            ["lines (directions x places x runs)", "720 (16 x 3 x 15)",
             f"{fmt(details.get('lines'))} ({fmt(details.get('directions'))} x "
             f"{fmt(len(details.get('places') or []))} x {fmt(details.get('runs'))})"],
            ["points at the longest distance", "240 at 5 in",
             f"{fmt(last.get('points'))} at {fmt(last.get('length_m'))} m" if last else "–"],
            ["chi-square: distances not rejected / tested (confidence 0.9)",
             "all but 2 (2 in and 5 in 'significant')",
             f"{sum(r.get('verdict') == 'accept' for r in tested)} / {len(tested)}"],
            ["displacement distribution", "Gaussian (Fig. 3)",
             {"true": "accepted", "false": "rejected"}.get(str(details.get("model_accepted")).lower(),
                                                          "not tested") + " by the chi-square test"],
        ]
    if name == "peg-in-hole":
        return [["direction decisions", "eq. 13 on N = 200 points, Newton",
                 f"{fmt(details.get('planning estimator (as the planner node)'))} estimator on "
                 f"{fmt(details.get('planning samples per decision'))} samples, global grid + Newton"],
                ["criterion of the served plan", "eq. 8 per step",
                 {"executed": "the whole plan's executed success probability (common random numbers, "
                              "global grid + Newton over the directions)",
                  "eq8": "eq. 8 per step"}.get(details.get("served plan (planner node's peg_in_hole.planner)"),
                                               "–")],
                ["Monte-Carlo points of eq. 13 (the Psi(phi) figure)", "200",
                 fmt(details.get("Monte-Carlo points of eq. 13 (figure)"))],
                ["sigma (initial std), sigma^m (our sigma_m^2), v, dt", "0.1, 0.03, 1, 1",
                 f"{fmt(details.get('sigma_0'))}, {fmt((details.get('sigma_m') or 0.0) ** 2)}, "
                 f"{fmt(details.get('v'))}, {fmt(details.get('dt'))}"],
                ["segments of the eq. 8 plan, of the served plan", "3 (AB, BC, CD)",
                 f"{fmt(max(len(details.get('eq. 8 waypoints A, B, C, ...') or []) - 1, 0))}, "
                 f"{fmt(max(len(details.get('waypoints A, B, C, ...') or []) - 1, 0))}"]]
    return []


def _experiment_section(name: str, entry: dict[str, Any]) -> list[str]:
    lines = [f"## {TITLES.get(name, name)}", ""]
    status = entry.get("status", "?")
    lines.append(f"Status: **{status}**, wall time {fmt(entry.get('wall_time_s'), 3)} s.")
    if entry.get("error"):
        lines.append(f"Error: {_code(entry['error'])}")
    lines.append("")
    results = entry.get("results") or {}
    sigmas = _sigma_rows(results)
    if sigmas:
        lines += ["### Injected vs estimated", ""]
        lines += _table(["parameter", "injected", "estimated", "95 % interval", "injected inside"], sigmas)
    chi = _chi_rows(results)
    if chi:
        lines += ["### Chi-square goodness of fit per crossing distance", ""]
        lines += _table(["distance [m]", "points", "variance [m^2]", "eq. 4 variance [m^2]", "chi^2", "dof", "p",
                         "confidence level", "verdict"], chi)
    planners = _planner_rows(results)
    if planners:
        lines += ["### Predicted vs measured success", ""]
        lines += ["A row detects a difference from its prediction of at least the given 3 standard errors "
                  "(3 sqrt(p (1 - p) / n)).", ""]
        lines += _table(["planner", "predicted", "trials", "successes", "measured", "95 % interval",
                         "detects ±", "prediction inside"], planners)
    side = _side_by_side_rows(results)
    if side:
        lines += ["### The planners side by side: predicted vs measured success", "",
                  "z = (predicted - measured) / sqrt(se_p^2 + se_m^2); agreement within 3 standard errors, which "
                  "is the smallest difference a row detects (its column).", ""]
        lines += _table(["planner", "trials", "successes", "predicted ± SE", "measured ± SE", "z", "detects ±",
                         "agrees"], side)
    started = _start_in_contact_rows(results)
    if started:
        lines += ["### Trials that started in contact (the surface behind the start: a failure)", ""]
        lines += _table(["planner", "predicted P(s_c <= 0)", "trials", "measured rate"], started)
    sweep = _sweep_rows(results)
    if sweep:
        lines += ["### The sweep: Psi{S} of each planner and baseline per scenario (d = 0.1 m)", "",
                  "Computed once for the configured impact model (`python -m puma_uncertainty.suite.vp_sweep`, "
                  "about 100 s) and shown from its table; the last column is the optimiser's margin over the best "
                  "baseline (>= -1e-4 is the acceptance).", ""]
        lines += _table(["tau_max [s]", "f_max [N]", "sigma_w0 [m]", "optimised", "upper bound", "step-by-step",
                         "best constant", "best brake", "margin"], sweep)
    details = _details(results)
    if details:
        lines += ["### Details", ""] + _table(["quantity", "value"], details)
    timing = [[f"`{fmt(k)}`", fmt(v)] for k, v in (results.get("timing") or {}).items()
              if v is None or isinstance(v, (int, float, str, bool))]
    if timing:
        lines += ["### Timing (wall clock: not results, differs between runs of one seed)", ""]
        lines += _table(["quantity", "value"], timing)
    figures = entry.get("figures") or {}
    if figures:
        lines += ["### Figures", ""]
        for key, path in figures.items():
            lines += [f"![{key}]({path})", "", f"*{key}*", ""]
    beside = _beside_the_paper(name, results)
    if beside:
        lines += ["### Beside the paper's numbers", ""]
        lines += _table(["quantity", "paper", "this run"], beside)
    paper = PAPER.get(name)
    if paper:
        lines += ["### The paper (its figures are not available: its stated results)", ""]
        lines += [f"- {item}" for item in paper] + [""]
    return lines


def render_markdown(data: dict[str, Any]) -> str:
    """The report's Markdown from the content of results.json."""
    lines = ["# puma_uncertainty: Timcenko & Allen (1992) reproduced on a simulated PUMA-560", ""]
    complete = data.get("complete", False)
    lines.append(f"Created {fmt(data.get('created_utc'))} (UTC); "
                 f"{'complete' if complete else '**incomplete**'}; total wall time "
                 f"{fmt(data.get('wall_time_s'), 3)} s.")
    if data.get("error"):
        lines.append(f"Stopped by: {_code(data['error'])}")
    lines.append("")
    experiments = data.get("experiments") or {}
    if experiments:
        lines += ["## Summary", ""]
        rows = [[TITLES.get(n, n), fmt(e.get("status")), fmt(e.get("wall_time_s"), 3), fmt(e.get("headline") or "")]
                for n, e in experiments.items()]
        lines += _table(["experiment", "status", "wall time [s]", "result"], rows)
    for name, entry in experiments.items():
        lines += _experiment_section(name, entry)

    lines += ["## Parameters and seeds", ""]
    options = data.get("options") or {}
    if options:
        lines += _table(["option", "value"], [[f"`{k}`", fmt(v)] for k, v in options.items()])
    for node, info in (data.get("nodes") or {}).items():
        params = info.get("parameters") or {}
        lines += [f"### Node `{node}`", ""]
        source = info.get("params_file")
        if source:
            lines += [f"Parameters from `{source}` with the overrides of this run.", ""]
        if params:
            lines += _table(["parameter", "value"], [[f"`{k}`", fmt(v)] for k, v in params.items()])
        if info.get("log"):
            lines += [f"Log: [{info['log']}]({info['log']}); exit code {fmt(info.get('exit_code'))}.", ""]

    software = data.get("software") or {}
    if software:
        lines += ["## Software", ""]
        lines += _table(["component", "version"], [[k, fmt(v)] for k, v in software.items()])
    env = data.get("environment") or {}
    if env:
        lines += _table(["environment", "value"], [[k, fmt(v)] for k, v in env.items()])

    bag = data.get("bag")
    if bag:
        lines += ["## Bag", ""]
        lines.append(f"[{bag.get('path')}]({bag.get('path')}) ({fmt(bag.get('storage'))}, "
                     f"{fmt(bag.get('message_count'))} messages).")
        lines.append("")
        topics = bag.get("topics") or {}
        if topics:
            lines += _table(["topic", "type", "messages"],
                            [[f"`{t}`", f"`{v[0]}`", fmt(v[1])] for t, v in sorted(topics.items())])
    return "\n".join(lines).rstrip() + "\n"


# -- Markdown -> HTML ----------------------------------------------------------------------------
# CommonMark with GFM tables. Two of the "commonmark" preset's options turned off: raw HTML (a
# results string such as an error message is shown as text, never injected into the page) and
# XHTML's "<img ... />" (the page is HTML5, like its "<meta ...>").
_MARKDOWN = MarkdownIt("commonmark", {"html": False, "xhtmlOut": False}).enable("table")
_STYLE = ("body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;line-height:1.4}"
          "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;padding:0.2em 0.5em;"
          "text-align:left}th{background:#eee}img{max-width:100%}code{background:#f4f4f4}")


def markdown_to_html(markdown: str, title: str = "puma_uncertainty report") -> str:
    """The page of :func:`render_markdown`'s Markdown (markdown-it-py: CommonMark and GFM tables)."""
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
            + _MARKDOWN.render(markdown) + "</body>\n</html>\n")


# -- files ---------------------------------------------------------------------------------------
def load_results(results_dir: str | os.PathLike[str]) -> dict[str, Any]:
    folder = Path(results_dir)
    if not folder.exists():
        raise FileNotFoundError(f"results directory {str(folder)!r} does not exist")
    if not folder.is_dir():
        raise ReportError(f"results directory {str(folder)!r} is not a directory")
    path = folder / RESULTS_FILE
    if not path.is_file():
        raise ReportError(f"results directory {str(folder)!r} has no {RESULTS_FILE}")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ReportError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(data, dict):
        raise ReportError(f"{path}: expected a JSON object")
    return data


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


def write_report(results_dir: str | os.PathLike[str], data: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """Write report.md and report.html into ``results_dir`` (from its results.json unless ``data``)."""
    folder = Path(results_dir)
    content = load_results(folder) if data is None else data
    markdown = render_markdown(content)
    md_path, html_path = folder / "report.md", folder / "report.html"
    try:
        _write_atomically(md_path, markdown)
        _write_atomically(html_path, markdown_to_html(markdown))
    except OSError as error:
        raise ReportError(f"cannot write the report into {str(folder)!r}: {error}") from None
    return md_path, html_path
