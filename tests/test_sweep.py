"""vantage sweep: one row per method and count, each with its result kept; the optimum never falls as
cameras are added and no method beats it; a goal nobody reaches is said, not guessed."""
from __future__ import annotations

import json

import launcher
from conftest import ROOT

SCENARIO = str(ROOT / "scenarios" / "multi_target_2cams.yaml")


def test_a_sweep_of_one_to_three_cameras(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert launcher.main(["sweep", SCENARIO, "--agents", "1..3", "--goal", "0.99", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    sweep = json.loads((out / "sweep.json").read_text())
    assert sweep["goal"] == 0.99 and (out / "sweep.png").stat().st_size > 0
    rows = {(r["method"], r["agents"]): r for r in sweep["rows"]}
    assert set(rows) == {(m, n) for m in ("agents", "greedy", "optimum") for n in (1, 2, 3)}
    for row in rows.values():  # each row's own result, the coverage it reports
        result = json.loads((out / row["result"]).read_text())
        assert result["coverage"]["all"] == row["coverage"]
    optimum = [rows[("optimum", n)]["coverage"] for n in (1, 2, 3)]
    assert all(rows[("optimum", n)]["optimal"] for n in (1, 2, 3))
    assert optimum == sorted(optimum) and optimum[0] < optimum[2]
    for (method, n), row in rows.items():
        assert row["coverage"] <= rows[("optimum", n)]["coverage"] + 1e-9, (method, n)
        if method == "agents":
            assert row["bound"] >= rows[("optimum", n)]["coverage"] - 1e-9  # the certificate holds
    # no count reaches 99%: said per method, and fewest is null
    assert sweep["fewest"] == {"agents": None, "greedy": None, "optimum": None}
    assert printed.count("no count up to 3 reaches 99%") == 3


def test_the_fewest_cameras_for_a_reachable_goal(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert launcher.main(["sweep", SCENARIO, "--agents", "1,2", "--methods", "greedy,optimum", "--goal", "0.4",
                          "--out", str(out)]) == 0
    sweep = json.loads((out / "sweep.json").read_text())
    coverage = {(r["method"], r["agents"]): r["coverage"] for r in sweep["rows"]}
    assert coverage[("optimum", 1)] < 0.4 <= coverage[("optimum", 2)]
    assert sweep["fewest"]["optimum"] == 2
    assert "optimum: 2 cameras reach 40%" in capsys.readouterr().out


def test_bad_sweep_options_are_one_line_and_exit_2(tmp_path, capsys):
    for options in (["--agents", "two"], ["--agents", "0..3"], ["--methods", "agents,oracle"], ["--goal", "1.5"]):
        assert launcher.main(["sweep", SCENARIO, "--out", str(tmp_path / "s"), *options]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("vantage: error: ") and options[0] in lines[0]
    assert not (tmp_path / "s").exists()


def test_a_run_that_fails_before_writing_is_a_failed_row_not_a_crash(tmp_path, capsys, monkeypatch):
    import launch.sweep

    def failing_run(scenario, agents, **options):  # exit 4 before any result.json, as a lost router gives
        return 4 if agents == 2 else real_run(scenario, agents=agents, **options)

    real_run = launch.sweep.run
    monkeypatch.setattr(launch.sweep, "run", failing_run)
    out = tmp_path / "sweep"
    assert launcher.main(["sweep", SCENARIO, "--agents", "1,2", "--methods", "agents,greedy", "--out", str(out)]) == 0
    rows = {(r["method"], r["agents"]): r for r in json.loads((out / "sweep.json").read_text())["rows"]}
    assert rows[("agents", 2)]["coverage"] is None and rows[("agents", 2)]["exit"] == 4
    assert rows[("agents", 1)]["coverage"] > 0 and rows[("greedy", 2)]["coverage"] > 0
    assert "agents: 1 of 2 runs failed before writing a result (cameras 2)" in capsys.readouterr().out


def test_more_cameras_than_the_room_holds_is_refused_before_any_run(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert launcher.main(["sweep", SCENARIO, "--agents", "1,100000", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cameras[0].count: 100000 cameras" in err[0] and not out.exists()
