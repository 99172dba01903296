"""puma_uncertainty.progress.Progress: a bar on a terminal, one plain line per tenth elsewhere."""
import io
import re

from puma_uncertainty.progress import Progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


LINE = re.compile(r"^sweep: (\d+)/40 trials \((\d+) %\), [0-9.e+]+/s, (\d+|\?) s left, sigma_c 0\.5$")


def test_plain_lines_one_per_tenth_with_rate_and_time_left():
    out = io.StringIO()   # not a terminal: plain lines even when a bar is asked for
    p = Progress("sweep", bar=True, stream=out)
    p.note(sigma_c=0.5)
    p.total(40)
    for _ in range(40):
        p.advance()
    p.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 10, lines
    done = [int(LINE.match(line).group(1)) for line in lines]
    assert done == [4 * k for k in range(1, 11)]
    assert lines[-1].startswith("sweep: 40/40 trials (100 %)") and lines[-1].endswith("0 s left, sigma_c 0.5")


def test_a_bar_on_a_terminal_and_nothing_plain():
    out = Terminal()
    p = Progress("sweep", bar=True, stream=out)
    p.total(40, unit="line")
    p.advance(40)
    p.close()
    text = out.getvalue()
    assert "40/40" in text and "line" in text
    assert not LINE.search(text)


def test_no_bar_on_a_terminal_when_switched_off():
    out = Terminal()
    p = Progress("sweep", bar=False, stream=out)
    p.total(2)
    p.advance(2)
    assert out.getvalue().splitlines()[-1].startswith("sweep: 2/2 trials (100 %)")
