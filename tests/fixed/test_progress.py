"""The design's progress (codegen.fixed.progress): reported stages reach the installed reporter,
and the terminal bar shows only for work longer than its delay and only on a terminal."""

from __future__ import annotations

import io
import time

from rich.console import Console

from kappa.codegen.fixed import progress


def test_reports_reach_the_installed_reporter_and_nothing_else():
    seen = []
    progress.report("outside", 0, 1)  # no reporter: nothing happens
    with progress.reporting(lambda *a: seen.append(a)):
        progress.report("word lengths", 3, 40)
        with progress.reporting(lambda *a: seen.append(("inner",) + a)):
            progress.report("alignment", 1, None)
        progress.report("roundings", 2, 7)
    progress.report("after", 0, 1)
    assert seen == [("word lengths", 3, 40), ("inner", "alignment", 1, None), ("roundings", 2, 7)]


def test_the_design_reports_its_stages(spec):
    """A design's search calls report with the stages the bar shows (from a small design: one
    cell per tunable, only the one-step budget at the defaults)."""
    from kappa.codegen.fixed.design import FixedDesign, FixedOptions

    stages = set()
    with progress.reporting(lambda stage, done, total: stages.add(stage.split(" (")[0])):
        FixedDesign(spec, fixed=FixedOptions(splits={n: 1 for n in ("prediction_time", "observer_eps", "sample_time",
                                                                  "control_weight", "torque_limit")},
                                             search_width=1, range_budget_fraction=None,
                                             drift_budget_fraction=None)).chosen
    assert {"ranges of the derived constants", "ranges of the step", "word lengths", "roundings",
            "byte alignment"} <= stages


def _terminal() -> tuple[Console, io.StringIO]:
    out = io.StringIO()
    return Console(file=out, force_terminal=True, width=100), out


def test_the_bar_shows_for_long_work_on_a_terminal():
    console, out = _terminal()
    with progress.terminal_bar("design", delay_s=0.05, console=console):
        for i in range(10):
            progress.report("word lengths", i, 10)
            time.sleep(0.1)
    assert "design: word lengths" in out.getvalue()


def test_the_bar_stays_away_from_short_work_and_from_pipes():
    console, out = _terminal()
    with progress.terminal_bar("design", delay_s=30.0, console=console):
        progress.report("word lengths", 1, 10)
    assert out.getvalue() == ""
    pipe = io.StringIO()
    with progress.terminal_bar("design", delay_s=0.0, console=Console(file=pipe, force_terminal=False)):
        progress.report("word lengths", 1, 10)
        time.sleep(0.2)
    assert pipe.getvalue() == ""
