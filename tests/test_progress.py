"""Progress bars (tqdm): drawn on a terminal, silent on a redirected stream, forced by ``progress=True``."""
from __future__ import annotations

import io

import twostage as ts
from twostage.progress import ProgressBar, as_progress


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_bar_on_a_terminal_counts_every_trial():
    s = Tty()
    p = ProgressBar(s, mininterval=0)
    p.start("robust_mpc / uniform")
    for i in range(1, 4):
        p(i, 3)
    assert p._bar.n == 3 and p._bar.total == 3
    p.finish()
    text = s.getvalue()
    assert "robust_mpc / uniform" in text and "3/3" in text and "trial" in text and text.endswith("\r")
    assert p._bar is None


def test_silent_when_not_a_terminal_unless_forced():
    quiet = io.StringIO()
    q = ProgressBar(quiet)
    q.start("x")
    q(1, 2)
    q.finish()
    assert quiet.getvalue() == ""
    forced = io.StringIO()
    f = ProgressBar(forced, only_tty=False, unit="flight", mininterval=0)
    f(1, 2)
    f(2, 2)
    f.finish()
    assert "2/2" in forced.getvalue() and "flight" in forced.getvalue()


def test_as_progress():
    assert as_progress(None) is None and as_progress(False) is None
    assert isinstance(as_progress(True), ProgressBar) and not as_progress(True).disabled
    bar = ProgressBar(io.StringIO())
    assert as_progress(bar) is bar
    calls = []
    wrapped = as_progress(lambda *a: calls.append(a))
    wrapped.start("x")
    wrapped(1, 2, None)
    wrapped.finish()
    assert calls == [(1, 2, None)]


def test_solve_reports_every_trial_to_a_callable():
    seen = []
    res = ts.solve("thesis-ch5", trials=2, workers=1, progress=lambda done, total, rec: seen.append((done, total)))
    runs = len(res.to_dict()["runs"])
    # one (done, total) sequence 1..2 per run (controller x sampler)
    assert seen == [(1, 2), (2, 2)] * runs
