"""report.html checked in a real browser: headless Chromium loads it, every image must load and
nothing may stick out of the page; a full-page screenshot is saved (stdlib only, ROS-free).

Chromium is driven over the DevTools protocol on a pair of pipes (``--remote-debugging-pipe``:
file descriptors 3 and 4 of the browser, NUL-terminated JSON messages), so it opens no socket to
be driven; it is started headless, without network services (no sync, component updates or
background fetches) and with a throw-away profile, loads a ``file://`` URL and is killed when
the ``timeout`` runs out.

``python -m puma_uncertainty.report.browser_check results/<time>`` checks a results directory
(exit status 1 with the reasons when the check fails, 2 when no Chromium is installed) and writes
``report.png`` beside ``report.html``.
"""
from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["BrowserCheck", "BrowserError", "VIEWPORT", "check_report", "find_chromium"]

VIEWPORT = (1280, 900)
"""CSS pixels of the window the page is laid out in (a laptop screen)"""
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "chrome")
FLAGS = ("--headless", "--disable-gpu", "--no-first-run", "--no-default-browser-check", "--disable-sync",
         "--disable-background-networking", "--disable-component-update", "--disable-default-apps",
         "--disable-extensions", "--disable-breakpad", "--metrics-recording-only", "--mute-audio",
         "--hide-scrollbars", "--remote-debugging-pipe")

# Runs in the page once it has loaded: waits for every image to settle, then measures.
CHECK_JS = r"""
(async () => {
  const imgs = Array.from(document.images);
  await Promise.all(imgs.map(i => i.complete ? null : new Promise(r => { i.onload = r; i.onerror = r; })));
  const width = document.documentElement.clientWidth;
  const images = imgs.map(i => { const r = i.getBoundingClientRect();
    return {src: i.getAttribute('src'), loaded: i.complete && i.naturalWidth > 0,
            natural: [i.naturalWidth, i.naturalHeight], shown: [r.width, r.height]}; });
  const cut = [];
  for (const el of document.body.querySelectorAll('*')) {
    const r = el.getBoundingClientRect();
    const what = el.tagName.toLowerCase() + ' "' +
                 (el.textContent || el.getAttribute('src') || '').trim().slice(0, 50) + '"';
    if (r.width > 0 && (r.left < -0.5 || r.right > width + 0.5))
      cut.push(what + ' spans x = ' + r.left.toFixed(1) + ' ... ' + r.right.toFixed(1) + ' px of ' + width);
    const style = getComputedStyle(el);
    if ((style.overflowX !== 'visible' && el.scrollWidth > el.clientWidth + 1) ||
        (style.overflowY !== 'visible' && el.scrollHeight > el.clientHeight + 1))
      cut.push(what + ' clips its content (' + el.scrollWidth + 'x' + el.scrollHeight + ' in ' +
               el.clientWidth + 'x' + el.clientHeight + ')');
  }
  return {width, scrollWidth: document.documentElement.scrollWidth,
          height: document.documentElement.scrollHeight, images, cut};
})()
"""


class BrowserError(RuntimeError):
    """Chromium did not start, answer or load the page in time."""


@dataclass
class BrowserCheck:
    """What the browser saw: ``images`` (src, loaded, natural and shown size [px]), ``cut``
    (elements outside the page or clipping their content), the page's sizes [CSS px]."""

    url: str
    width: int
    scroll_width: int
    height: int
    images: list[dict[str, Any]]
    cut: list[str]
    screenshot: Path | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def find_chromium() -> str | None:
    """The Chromium executable on PATH (``PUMA_UNCERTAINTY_CHROMIUM`` overrides), or None."""
    override = os.environ.get("PUMA_UNCERTAINTY_CHROMIUM")
    if override:
        return shutil.which(override) or (override if os.access(override, os.X_OK) else None)
    return next((path for path in map(shutil.which, CHROMIUM_NAMES) if path), None)


class _Pipe:
    """The DevTools protocol over the browser's fds 3 (commands in) and 4 (answers, events out)."""

    def __init__(self, to_browser: int, from_browser: int, deadline: float) -> None:
        self._out, self._in, self._deadline = to_browser, from_browser, deadline
        self._buffer = b""
        self._next = 0
        self.events: list[dict[str, Any]] = []

    def _read(self) -> dict[str, Any]:
        while b"\0" not in self._buffer:
            left = self._deadline - time.monotonic()
            if left <= 0 or not select.select([self._in], [], [], left)[0]:
                raise BrowserError("no answer from Chromium before the timeout")
            chunk = os.read(self._in, 1 << 20)
            if not chunk:
                raise BrowserError("Chromium closed its DevTools pipe (did it start?)")
            self._buffer += chunk
        message, _, self._buffer = self._buffer.partition(b"\0")
        return json.loads(message)

    def call(self, method: str, session: str | None = None, **params: Any) -> dict[str, Any]:
        self._next += 1
        request: dict[str, Any] = {"id": self._next, "method": method, "params": params}
        if session:
            request["sessionId"] = session
        os.write(self._out, json.dumps(request).encode() + b"\0")
        while True:
            message = self._read()
            if message.get("id") == self._next:
                if "error" in message:
                    raise BrowserError(f"{method}: {message['error']}")
                return message.get("result", {})
            self.events.append(message)

    def wait_event(self, method: str, session: str) -> None:
        while not any(e.get("method") == method and e.get("sessionId") == session for e in self.events):
            self.events.append(self._read())


def _start(chromium: str, profile: str) -> tuple[subprocess.Popen, int, int]:
    commands_r, commands_w = os.pipe()
    answers_r, answers_w = os.pipe()

    def fds_3_and_4() -> None:  # in the child: the protocol's pipes where Chromium expects them
        high = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (commands_r, answers_w)]  # never 3 or 4 already
        os.dup2(high[0], 3)  # inheritable; every other descriptor of ours is not (PEP 446)
        os.dup2(high[1], 4)

    args = [chromium, *FLAGS, f"--user-data-dir={profile}", f"--window-size={VIEWPORT[0]},{VIEWPORT[1]}"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        args.append("--no-sandbox")  # Chromium refuses to run as root with its sandbox
    proc = subprocess.Popen(args + ["about:blank"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, close_fds=False, preexec_fn=fds_3_and_4,
                            start_new_session=True)
    os.close(commands_r)
    os.close(answers_w)
    return proc, commands_w, answers_r


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, 9)  # its own session: the renderer and GPU processes go with it
        except ProcessLookupError:
            pass
    proc.wait(timeout=10)


def check_report(html_path: str | os.PathLike[str], screenshot: str | os.PathLike[str] | None = None,
                 timeout: float = 60.0, chromium: str | None = None, on_started: Any = None) -> BrowserCheck:
    """Load ``html_path`` in headless Chromium, measure (module docstring), save a full-page PNG to
    ``screenshot`` (None: none).  ``on_started(pid)`` is called once the browser answers (a test can
    look at its sockets then).  FileNotFoundError without the page or a Chromium; BrowserError when
    the browser fails or ``timeout`` [s] runs out."""
    page = Path(html_path).resolve()
    if not page.is_file():
        raise FileNotFoundError(f"html_path={str(page)!r}: no such file")
    chromium = chromium or find_chromium()
    if chromium is None:
        raise FileNotFoundError(f"no Chromium found (looked for {', '.join(CHROMIUM_NAMES)} on PATH); "
                                "e.g. apt-get install chromium")
    deadline = time.monotonic() + timeout
    with tempfile.TemporaryDirectory(prefix="puma_report_browser_") as profile:
        proc, to_browser, from_browser = _start(chromium, profile)
        try:
            pipe = _Pipe(to_browser, from_browser, deadline)
            target = pipe.call("Target.createTarget", url="about:blank")["targetId"]
            session = pipe.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
            if on_started is not None:
                on_started(proc.pid)
            pipe.call("Page.enable", session)
            pipe.call("Emulation.setDeviceMetricsOverride", session, width=VIEWPORT[0], height=VIEWPORT[1],
                      deviceScaleFactor=1, mobile=False)
            pipe.call("Page.navigate", session, url=page.as_uri())
            pipe.wait_event("Page.loadEventFired", session)
            found = pipe.call("Runtime.evaluate", session, expression=CHECK_JS, returnByValue=True,
                              awaitPromise=True)
            if "exceptionDetails" in found:
                raise BrowserError(f"the check script failed: {found['exceptionDetails']}")
            value = found["result"]["value"]
            result = BrowserCheck(page.as_uri(), value["width"], value["scrollWidth"], value["height"],
                                  value["images"], value["cut"])
            if screenshot is not None:
                shot = pipe.call("Page.captureScreenshot", session, format="png", captureBeyondViewport=True,
                                 clip={"x": 0, "y": 0, "width": value["width"], "height": value["height"],
                                       "scale": 1})
                result.screenshot = Path(screenshot)
                result.screenshot.write_bytes(base64.b64decode(shot["data"]))
            try:
                pipe.call("Browser.close")
            except BrowserError:
                pass  # it may close the pipe before answering
        finally:
            os.close(to_browser)
            os.close(from_browser)
            _stop(proc)
    result.problems = ([f"image {i['src']!r} did not load" for i in result.images if not i["loaded"]]
                       + result.cut
                       + ([f"the page is {result.scroll_width} px wide in a {result.width} px window"]
                          if result.scroll_width > result.width else []))
    return result


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m puma_uncertainty.report.browser_check RESULTS_DIR", file=sys.stderr)
        return 2
    folder = Path(args[0])
    try:
        result = check_report(folder / "report.html", folder / "report.png")
    except FileNotFoundError as error:
        print(error, file=sys.stderr)
        return 2
    print(f"{result.url}: {len(result.images)} images, {result.height} px tall; screenshot {result.screenshot}")
    for problem in result.problems:
        print(f"  {problem}", file=sys.stderr)
    return 0 if result.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
