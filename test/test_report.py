"""report.md / report.html from results.json."""
from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest
from scipy import stats

from puma_uncertainty.report.report import (
    ReportError,
    load_results,
    markdown_to_html,
    render_markdown,
    wilson_interval,
    write_report,
)

RESULTS = {
    "schema": "puma_uncertainty.results/1",
    "created_utc": "2026-01-01T00:00:00+00:00",
    "complete": True,
    "wall_time_s": 12.5,
    "options": {"seed": 7, "runs": 15, "directions": 16, "places": 3},
    "software": {"python": "3.11.9", "numpy": "2.4.6", "rosbags": "0.11.9", "ros_distro": "jazzy"},
    "environment": {"ROS_DOMAIN_ID": "42"},
    "nodes": {"puma_sim": {"params_file": "/x/config/puma_sim.yaml", "parameters": {"sigma_c": 0.001, "seed": 7},
                           "log": "logs/puma_sim.log", "exit_code": 0}},
    "bag": {"path": "bag", "storage": "mcap", "message_count": 30,
            "topics": {"/cmd_vel": ["geometry_msgs/msg/TwistStamped", 10],
                       "/tool_pose": ["geometry_msgs/msg/PoseWithCovarianceStamped", 20]}},
    "experiments": {
        "control": {
            "status": "ok", "wall_time_s": 5.0, "headline": "sigma_m = 0.0031",
            "results": {
                "sigma_c": {"injected": 0.001, "estimate": 0.00102, "ci": [0.00095, 0.0011]},
                "sigma_m": {"injected": 0.003, "estimate": 0.0045, "ci": [0.004, 0.005]},
                "chi_square": [{"length_m": 0.0254, "points": 240, "statistic": 9.1, "dof": 9,
                                "p_value": 0.43, "confidence_level": 0.57, "verdict": "accept",
                                "variance": 1.1e-6, "predicted_variance": 1.0e-6}],
                "lines": 720,
            },
            "figures": {"variance vs distance": "figures/control_variance.png"},
        },
        "velocity-profile": {
            "status": "ok", "wall_time_s": 3.0,
            "results": {"planners": [{"name": "global", "predicted": 0.8, "trials": 100, "successes": 78},
                                     {"name": "constant", "predicted": 0.2, "trials": 100, "successes": 50}]},
            "figures": {},
        },
        "peg-in-hole": {"status": "failed", "wall_time_s": 0.1, "error": "RuntimeError: planner | down"},
    },
}


class _Collect(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.images: list[str] = []
        self.stack: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag == "img":
            self.images.append(dict(attrs)["src"])
        elif tag not in ("meta", "br"):
            self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"unbalanced </{tag}>"
        self.stack.pop()


def test_markdown_holds_every_section() -> None:
    md = render_markdown(RESULTS)
    for text in ("## Summary", "Control uncertainty", "Injected vs estimated", "Chi-square",
                 "Predicted vs measured", "Parameters and seeds", "## Software", "## Bag",
                 "0.11.9", "jazzy", "`seed`", "/tool_pose", "its stated results", "720 lines",
                 "2in and 5in", "![variance vs distance](figures/control_variance.png)", "failed"):
        assert text in md, text
    # sigma_m's injected value lies outside its interval: flagged
    sigma_m_row = next(line for line in md.splitlines() if line.startswith("| `sigma_m`"))
    assert "**no**" in sigma_m_row
    # "|" in an error message: verbatim in its code span (a code span has no backslash escapes)
    assert "Error: `RuntimeError: planner | down`" in md


def test_measured_success_gets_an_interval() -> None:
    md = render_markdown(RESULTS)
    row = next(line for line in md.splitlines() if line.startswith("| global"))
    lo, hi = wilson_interval(78, 100)
    assert f"[{lo:.4g}, {hi:.4g}]" in row and "| yes |" in row
    constant = next(line for line in md.splitlines() if line.startswith("| constant"))
    assert "**no**" in constant  # predicted 0.2, measured 0.5 +- 0.1


@pytest.mark.parametrize(("k", "n"), [(0, 10), (5, 10), (10, 10), (78, 100)])
def test_wilson_interval_covers_like_a_95_percent_interval(k: int, n: int) -> None:
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    # the interval's ends are where the score test's p-value is 0.05
    z = stats.norm.ppf(0.975)
    for p in (lo, hi):
        if 0 < p < 1:
            assert abs(abs(k / n - p) / (p * (1 - p) / n) ** 0.5 - z) < 1e-6


def test_html_is_rendered_from_the_same_content() -> None:
    md = render_markdown(RESULTS)
    page = markdown_to_html(md)
    parser = _Collect()
    parser.feed(page)
    assert parser.stack == ["html"] or parser.stack == []
    assert parser.images == ["figures/control_variance.png"]
    assert parser.tags.count("table") == md.count("\n|---")
    assert page.count("<h2>") == len(re.findall(r"^## ", md, flags=re.M))
    assert "<code>sigma_c</code>" in page and "&lt;" not in md
    assert "planner | down" in page


def test_html_shows_results_as_text_with_their_tables_images_and_links() -> None:
    """What the report relies on in markdown-it-py (CommonMark, GFM tables, raw HTML off)."""
    entry = {"status": "failed", "wall_time_s": 1.0, "error": "ValueError: <script>alert(1)</script> | `x`",
             "results": {"details": {"a | b": "<img src=x onerror=alert(1)> | c"}},
             "figures": {"plan": "figures/peg_in_hole_plan.png"}}
    md = render_markdown({**RESULTS, "experiments": {"peg-in-hole": entry}})
    assert "| `a \\| b` | <img src=x onerror=alert(1)> \\| c |" in md
    page = markdown_to_html(md)
    parser = _Collect()
    parser.feed(page)
    assert parser.stack == []
    # a "\|" inside a code span of a table cell is the cell's text "|", not a column
    assert "<td><code>a | b</code></td>\n<td>&lt;img src=x onerror=alert(1)&gt; | c</td>" in page
    # a results string is text: no tag of it reaches the page
    assert "<script" not in page and parser.images == ["figures/peg_in_hole_plan.png"]
    assert "s.\nError: <code>ValueError: &lt;script&gt;alert(1)&lt;/script&gt; | `x`</code></p>" in page
    assert '<img src="figures/peg_in_hole_plan.png" alt="plan">' in page
    assert '<a href="logs/puma_sim.log">logs/puma_sim.log</a>' in page
    assert page.startswith('<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
                           "<title>puma_uncertainty report</title>\n<style>body{")


def test_write_report_and_errors(tmp_path: Path) -> None:
    (tmp_path / "results.json").write_text(json.dumps(RESULTS))
    md, html = write_report(tmp_path)
    assert md.read_text() == render_markdown(load_results(tmp_path))
    assert html.read_text().startswith("<!DOCTYPE html>")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        write_report(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReportError, match="no results.json"):
        write_report(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "results.json").write_text("{not json")
    with pytest.raises(ReportError, match="not valid JSON"):
        write_report(tmp_path / "bad")
    assert not (tmp_path / "bad" / "report.md").exists()


def test_minimal_results_render() -> None:
    md = render_markdown({})
    assert md.startswith("# ") and "**incomplete**" in md
    markdown_to_html(md)


PEG = {"status": "ok", "wall_time_s": 2.0, "results": {
    "side_by_side": [
        {"name": "eq. 8 plan (paper)", "trials": 10_000, "successes": 8_100, "predicted": 0.81, "predicted_se": 0.003,
         "measured": 0.81, "measured_se": 0.004, "z": 0.0, "agrees": True},
        {"name": "executed-optimal plan, served, puma_sim", "trials": 300, "successes": 200, "predicted": 0.89,
         "predicted_se": 0.002, "measured": 0.667, "measured_se": 0.027, "z": 8.2, "agrees": False,
         "binomial_p": 1e-12}],
    "details": {"served plan (planner node's peg_in_hole.planner)": "executed",
                "eq. 8 waypoints A, B, C, ...": [[0, 1], [1, 1], [2, 0], [3, 0]],
                "waypoints A, B, C, ...": [[0, 1], [1, 1], [2, 0], [3, 0], [4, 0]]}}}


def test_the_peg_in_hole_planners_side_by_side() -> None:
    md = render_markdown({**RESULTS, "experiments": {"peg-in-hole": PEG}})
    assert "The planners side by side" in md
    rows = [line for line in md.splitlines() if line.startswith("| eq. 8 plan") or line.startswith("| executed-")]
    assert len(rows) == 2
    assert "0.81 ± 0.003" in rows[0] and rows[0].endswith("| yes |")
    assert "binomial p 1.00e-12" in rows[1] and rows[1].endswith("| **no** |")
    beside = next(line for line in md.splitlines() if line.startswith("| segments of the eq. 8 plan"))
    assert beside.endswith("| 3, 4 |")
    criterion = next(line for line in md.splitlines() if line.startswith("| criterion of the served plan"))
    assert "executed success probability" in criterion
    # the rows are not repeated as details
    assert "`side_by_side`" not in md


def test_velocity_profile_start_in_contact_and_sweep_tables() -> None:
    rows = [{"name": "optimised", "predicted": 0.7, "trials": 40, "successes": 27, "start_in_contact": 1,
             "predicted_start_in_contact": 0.0062}]
    sweep = [{"tau_max": 2.0, "f_max": 15.0, "sigma_w0": 0.04, "optimised": 0.61, "upper_bound": 0.63,
              "step_by_step": 0.6, "constant": 0.55, "brake": 0.6105}]
    entry = {"status": "ok", "results": {"planners": rows, "sweep": sweep}}
    md = render_markdown({"experiments": {"velocity-profile": entry}})
    lines = md.splitlines()
    started = lines[lines.index("### Trials that started in contact (the surface behind the start: a failure)") + 4]
    assert started == "| optimised | 0.0062 | 1 | 0.025 |", started
    row = next(line for line in lines if line.startswith("| 2 | 15 | 0.04 |"))
    assert row.endswith("| 0.61 | 0.63 | 0.6 | 0.55 | 0.6105 | -5.0e-04 |"), row   # the brake profile is better
    # a planner row without the start-in-contact keys (peg-in-hole) gets no such table
    md = render_markdown({"experiments": {"peg-in-hole": {"status": "ok", "results": {"planners": [
        {"name": "eq8", "predicted": 0.7, "trials": 10, "successes": 7}]}}}})
    assert "started in contact" not in md and "The sweep" not in md
