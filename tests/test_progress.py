"""Progress of long steps: a line with the time left on a terminal, nothing elsewhere; one progress over
every camera entry's tables."""
from __future__ import annotations

import io

from conftest import ROOT
from launch.status_line import Countdown, ProgressLine
from scene.problem import build_problem
from scene.scenario import load_scenario


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_terminal_sees_the_time_left_and_a_pipe_sees_nothing():
    terminal, pipe = Terminal(), io.StringIO()
    for stream in (terminal, pipe):
        progress = ProgressLine("feature tables, 3 camera entries", stream)
        for done in (0, 0.5, 1.25, 2, 3):
            progress(done, 3)
    assert pipe.getvalue() == ""
    last = terminal.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    assert last.startswith("feature tables, 3 camera entries: 100%") and "3/3 [" in last and "<" in last


def test_the_tables_of_every_entry_report_as_one_progress(tmp_path, monkeypatch):
    monkeypatch.setenv("VANTAGE_CACHE", str(tmp_path / "cache"))
    problem = build_problem(load_scenario(ROOT / "scenarios" / "plant_16.yaml"))
    reports: list[tuple[str, float, float]] = []
    problem.tables(True, lambda label: lambda done, total: reports.append((label, done, total)))
    labels = {label for label, _, _ in reports}
    assert labels == {f"inspected facets, {len(problem.models)} camera entries"}
    done = [d for _, d, _ in reports]
    assert done == sorted(done) and done[-1] == len(problem.models) == reports[-1][2]
    assert any(d != int(d) for d in done)  # an entry's own chunks move it between entries


def test_a_time_limited_step_counts_down_on_a_terminal_only():
    terminal, pipe = Terminal(), io.StringIO()
    for stream in (terminal, pipe):
        with Countdown("optimum (HiGHS, at most 60 s)", 60.0, stream, every_s=0.01) as countdown:
            while countdown.progress._bar is None:  # its first tick has been drawn
                countdown._done.wait(0.01)
    assert pipe.getvalue() == ""
    last = terminal.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    assert last.startswith("optimum (HiGHS, at most 60 s): 100%") and "60/60" in last
