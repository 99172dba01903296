"""report.html in a real browser (headless Chromium): every image loads, nothing is cut off, and a
screenshot lands in the results directory.  Skipped where no Chromium is installed
(Debian: ``apt-get install chromium``)."""
from __future__ import annotations

import copy
import struct
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import psutil  # noqa: E402
import pytest  # noqa: E402

from test_report import RESULTS  # noqa: E402

from puma_uncertainty.report.browser_check import VIEWPORT, check_report, find_chromium  # noqa: E402
from puma_uncertainty.report.report import write_report  # noqa: E402

pytestmark = pytest.mark.skipif(find_chromium() is None,
                                reason="no Chromium on PATH (Debian: apt-get install chromium); "
                                       "the browser check of report.html cannot run")

# the sizes of the project's figures (figures/*.py): (width, height) [in], dpi
FIGURES = {"figures/control_variance.png": ((7, 4), 120), "figures/peg_in_hole_plan.png": ((13, 4.2), 110),
           "figures/velocity_profile.png": ((6.4, 4.2), 120)}


def results_dir(tmp_path: Path, missing: str | None = None) -> Path:
    data = copy.deepcopy(RESULTS)
    data["experiments"]["velocity-profile"]["figures"] = {"profile": "figures/velocity_profile.png"}
    data["experiments"]["peg-in-hole"] = {"status": "ok", "wall_time_s": 1.0, "results": {},
                                          "figures": {"plan": "figures/peg_in_hole_plan.png"}}
    (tmp_path / "figures").mkdir()
    for name, (size, dpi) in FIGURES.items():
        if name != missing:
            fig, ax = plt.subplots(figsize=size)
            ax.plot([0, 1], [0, 1])
            fig.savefig(tmp_path / name, dpi=dpi)
            plt.close(fig)
    write_report(tmp_path, data)
    return tmp_path


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def listening(pid: int) -> list[str]:
    """Every listening inet socket of the process and its children, as 'address:port'."""
    procs = [psutil.Process(pid)] + psutil.Process(pid).children(recursive=True)
    out = []
    for proc in procs:
        for conn in proc.net_connections(kind="inet"):
            if conn.status == psutil.CONN_LISTEN:
                out.append(f"{conn.laddr.ip}:{conn.laddr.port}")
    return out


def test_report_html_loads_every_image_and_nothing_is_cut_off(tmp_path):
    folder = results_dir(tmp_path)
    sockets: list[str] = []
    result = check_report(folder / "report.html", folder / "report.png", timeout=120.0,
                          on_started=lambda pid: sockets.extend(listening(pid)))
    assert all(s.startswith(("127.", "::1")) for s in sockets), sockets  # driven over pipes: none at all
    assert result.ok, result.problems
    assert sorted(i["src"] for i in result.images) == sorted(FIGURES)
    for image in result.images:
        natural_w, natural_h = image["natural"]
        shown_w, shown_h = image["shown"]
        assert 0 < shown_w <= VIEWPORT[0] and shown_w <= natural_w
        assert abs(shown_h / shown_w - natural_h / natural_w) < 0.01  # scaled, not squashed
    assert result.screenshot == folder / "report.png"
    assert png_size(result.screenshot) == (result.width, result.height)
    assert result.height > VIEWPORT[1]  # the whole page, not the window


def test_a_missing_image_and_a_wide_table_are_reported(tmp_path):
    folder = results_dir(tmp_path, missing="figures/peg_in_hole_plan.png")
    html = (folder / "report.html").read_text()
    wide = ("<pre style=\"overflow:hidden;width:20em\">" + "x" * 400 + "</pre>"
            "<table><tr><td>" + "y" * 400 + "</td></tr></table>")
    (folder / "report.html").write_text(html.replace("</body>", wide + "</body>"))
    result = check_report(folder / "report.html", None, timeout=120.0)
    assert not result.ok
    assert "image 'figures/peg_in_hole_plan.png' did not load" in result.problems
    assert any("clips its content" in p for p in result.problems), result.problems
    assert any(p.startswith('table "yyy') and "spans x =" in p for p in result.problems), result.problems
    assert any(p.startswith("the page is ") for p in result.problems), result.problems
