"""Every CLI verb, given absurd numbers (negative, zero, huge, NaN) or a path it cannot write: exit 2 and
one line ``vantage: error: ...``, never a traceback, never a result half written."""
from __future__ import annotations

import subprocess
import sys

import pytest

import launcher
from conftest import ROOT, base_scenario, CUBE_FACES, CUBE_VERTICES

CUBE = str(ROOT / "scenarios" / "cube_two_cameras.yaml")
TRACE_DIR = ROOT / "tests"  # any existing folder: the checks come before anything is read from it
UNWRITABLE = "/proc/vantage-cannot-write-here"
"""A path in a file system that takes no new files, whoever runs the test (root included)."""

IN_PROCESS = [
    # (what, argv, words the line must hold)
    ("run agents 0", ["run", CUBE, "--agents", "0"], "--agents must be at least 1"),
    ("run agents huge", ["run", CUBE, "--agents", "1000000000"], "cameras[0].count: 1000000000 cameras"),
    ("run seed negative", ["run", CUBE, "--seed", "-1"], "seed"),
    ("run seed nan", ["run", CUBE, "--seed", "nan"], "--seed"),
    ("run out unwritable", ["run", CUBE, "--out", UNWRITABLE], "--out: cannot write"),
    ("run casebase unwritable", ["run", CUBE, "--casebase", UNWRITABLE], "--casebase: cannot write"),
    ("features out unwritable", ["features", CUBE, "--out", f"{UNWRITABLE}/f.csv"], "--out: cannot write"),
    ("greedy agents huge", ["greedy", CUBE, "--agents", "400"], "cameras[0].count: 400 cameras"),
    ("greedy agents negative", ["greedy", CUBE, "--agents", "-3"], "--agents must be at least 1"),
    ("greedy out unwritable", ["greedy", CUBE, "--out", f"{UNWRITABLE}/g.json"], "--out: cannot write"),
    ("optimum agents huge", ["optimum", CUBE, "--agents", "400"], "cameras[0].count: 400 cameras"),
    ("optimum time negative", ["optimum", CUBE, "--time-limit", "-5"], "--time-limit"),
    ("optimum time zero", ["optimum", CUBE, "--time-limit", "0"], "--time-limit"),
    ("optimum time nan", ["optimum", CUBE, "--time-limit", "nan"], "--time-limit"),
    ("optimum time inf", ["optimum", CUBE, "--time-limit", "inf"], "--time-limit"),
    ("optimum gap negative", ["optimum", CUBE, "--gap", "-0.1"], "--gap"),
    ("optimum gap one", ["optimum", CUBE, "--gap", "1"], "--gap"),
    ("sweep counts zero", ["sweep", CUBE, "--agents", "0..2"], "at least 1"),
    ("sweep counts huge", ["sweep", CUBE, "--agents", "1..1000000000"], "at most"),
    ("sweep count too many cameras", ["sweep", CUBE, "--agents", "1,5000"], "5000 cameras"),
    ("sweep goal nan", ["sweep", CUBE, "--goal", "nan"], "--goal"),
    ("sweep goal above one", ["sweep", CUBE, "--goal", "1.5"], "--goal"),
    ("sweep time negative", ["sweep", CUBE, "--time-limit", "-1"], "--time-limit"),
    ("sweep out unwritable", ["sweep", CUBE, "--out", UNWRITABLE], "--out: cannot write"),
    ("bench out unwritable", ["bench", CUBE, "--out", UNWRITABLE], "--out: cannot write"),
    ("replay rrd unwritable", ["replay", str(TRACE_DIR / "none.jsonl"), "--rrd", f"{UNWRITABLE}/r.rrd"], "--rrd"),
    ("export json unwritable", ["export", "result.json", "--json", f"{UNWRITABLE}/c.json"], "--json: cannot write"),
    ("certs agents huge", ["certs", UNWRITABLE, "--scenario", CUBE, "--agents", "1000000000"], "1000000000 cameras"),
    ("certs dir unwritable", ["certs", UNWRITABLE, "--scenario", CUBE], UNWRITABLE),
    ("casebase not a case base", ["casebase", "/proc/self/status"], "not a readable Vantage case base"),
]


@pytest.mark.parametrize("what,argv,words", IN_PROCESS, ids=[case[0] for case in IN_PROCESS])
def test_absurd_numbers_and_unwritable_paths(what, argv, words, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a default out/ must not land in the project
    code = launcher.main(argv)
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("vantage: error: ") and words in lines[0], err
    assert out == "" and sorted(tmp_path.iterdir()) == []


SERVICES = [
    ("bus lease negative", ["bus", "--lease-s", "-2"], "--lease-s"),
    ("bus lease nan", ["bus", "--lease-s", "nan"], "--lease-s"),
    ("registry timeout zero", ["registry", "--timeout", "0"], "--timeout"),
    ("scene server agents zero", ["scene-server", CUBE, "--agents", "0"], "--agents must be at least 1"),
    ("agent agents huge", ["agent", "--scenario", CUBE, "--id", "cam-1", "--agents", "1000000000"], "1000000000 cameras"),
    ("agent casebase unwritable", ["agent", "--scenario", CUBE, "--id", "cam-1", "--casebase", UNWRITABLE],
     "--casebase: cannot create the folder"),
]


@pytest.mark.parametrize("what,argv,words", SERVICES, ids=[case[0] for case in SERVICES])
def test_services_refuse_absurd_numbers_in_one_line(what, argv, words, tmp_path):
    """In processes of their own: the services point their fd 1 elsewhere for Zenoh's log."""
    done = subprocess.run([sys.executable, str(ROOT / "launcher.py"), *argv, "--connect", "tcp/127.0.0.1:9"]
                          if argv[0] not in ("bus",) else [sys.executable, str(ROOT / "launcher.py"), *argv],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and lines[0].startswith("vantage: error: ") and words in lines[0], done.stderr
    assert done.stdout == ""


def test_more_cameras_than_fit_apart_is_one_line_from_greedy_and_optimum(factory, capsys):
    """Two cameras that conflict wherever they stand (min_separation wider than the room): no arrangement
    exists. The optimum proves it and greedy meets it; neither prints a placement of one camera."""
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    data = base_scenario()
    data["utility"] = {"min_separation": 100.0}
    path = factory.scenario(data)
    for verb, words in (("optimum", "no arrangement of 2 cameras is free of conflicts"), ("greedy", "greedy placed 1 of 2")):
        assert launcher.main([verb, str(path)]) == 2
        out, err = capsys.readouterr()
        assert out == "" and len(err.strip().splitlines()) == 1 and words in err, err
