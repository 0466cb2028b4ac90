"""``vantage run --stay`` as real processes: the arrangement stays readable on the bus (``vantage
registry``, ``vantage result``), a camera started later plans around it and the launcher writes the
new arrangement as a revision, as it does when a camera is taken away, and ``vantage stop`` ends every
process of the session."""
from __future__ import annotations

import json
import os
import signal

from sessions import revisions, vantage, wait_for
from conftest import ROOT
from launch.process import ChildProcess, vantage_command

SCENARIO = ROOT / "scenarios" / "multi_target_2cams.yaml"
SESSION = "living-test"


def test_a_living_session_answers_for_its_arrangement_takes_a_joiner_and_stops(tmp_path, router):
    out, stderr = tmp_path / "out", tmp_path / "stderr"
    launcher = ChildProcess(vantage_command("run", str(SCENARIO), "--stay", "--connect", router, "--session", SESSION,
                                            "--mode", "coverage", "--out", str(out)), "run", stderr=stderr.open("w"))
    joiner = None
    try:
        wait_for(lambda: "the session stays" in stderr.read_text(), "staying line", 120)
        first = revisions(out)
        assert len(first) == 1 and first[0]["converged"] and first[0]["invariants"]["ok"]
        listed = vantage("registry", "--session", SESSION, "--connect", router, "--json")
        assert listed.returncode == 0, listed.stderr
        poses = {record["id"]: record["pose"] for record in json.loads(listed.stdout)}
        assert set(poses) == {"cam-1", "cam-2"} and all(pose["status"] == "final" for pose in poses.values())
        written = vantage("result", "--session", SESSION, "--connect", router, "--out", str(tmp_path / "now.json"))
        assert written.returncode == 0, written.stderr
        now = {a["id"]: a["position"] for a in json.loads((tmp_path / "now.json").read_text())["agents"]}
        assert now == {a["id"]: a["position"] for a in first[0]["agents"]}

        joiner = ChildProcess(vantage_command("agent", "--scenario", str(SCENARIO), "--agents", "3", "--id", "cam-3",
                                              "--connect", router, "--session", SESSION, "--mode", "coverage", "--join"),
                              "cam-3", log=tmp_path / "cam-3.log")
        final = json.loads(joiner.wait_for("FINAL ", 120)[len("FINAL "):])
        assert final["status"] == "final"
        latest = wait_for(lambda: (r := revisions(out)) and len(r) >= 2 and r[-1], "second revision", 60)
        agents = {a["id"]: a for a in latest["agents"]}
        assert set(agents) == {"cam-1", "cam-2", "cam-3"} and all(a["status"] == "final" for a in agents.values())
        assert latest["invariants"]["ok"], latest["invariants"]["violations"]
        assert agents["cam-3"]["position"] == final["position"]
        twin = vantage("agent", "--scenario", str(SCENARIO), "--agents", "3", "--id", "cam-3", "--connect", router,
                       "--session", SESSION, "--mode", "coverage", "--join")  # a second process of a live id
        assert twin.returncode == 2 and "camera 'cam-3' is live in session" in twin.stderr, twin.stderr
        assert len(twin.stderr.strip().splitlines()) == 1 and len(revisions(out)) == 2  # the session unharmed

        # a camera taken away (its process ends): the arrangement is written without it, still checked
        pid = next(record["pid"] for record in json.loads(
            vantage("registry", "--session", SESSION, "--connect", router, "--json").stdout) if record["id"] == "cam-2")
        os.kill(pid, signal.SIGTERM)
        latest = wait_for(lambda: (r := revisions(out)) and len(r) >= 3 and r[-1], "third revision", 60)
        statuses = {a["id"]: a["status"] for a in latest["agents"]}
        assert statuses["cam-2"] != "final" and statuses["cam-1"] == statuses["cam-3"] == "final"
        assert latest["invariants"]["ok"], latest["invariants"]["violations"]

        stopped = vantage("stop", "--session", SESSION, "--connect", router)
        assert stopped.returncode == 0, stopped.stderr
        assert launcher.popen.wait(60) == 0, stderr.read_text()
        assert joiner.popen.wait(30) == 0  # a hand-started agent hears the stop too
    finally:
        for process in (joiner, launcher):
            if process is not None:
                process.stop()
    again = vantage("registry", "--session", SESSION, "--connect", router)
    assert again.returncode == 0 and "0 live agent(s)" in again.stdout


def test_stop_and_result_of_a_session_nobody_answers_for_say_so_in_one_line(tmp_path, router):
    for args in (("stop",), ("result", "--out", str(tmp_path / "r.json"))):
        done = vantage(*args, "--session", "nobody-here", "--connect", router, "--timeout", "0.5")
        assert done.returncode == 2
        assert done.stderr.count("\n") == 1 and "nobody-here" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "r.json").exists()


def test_a_signal_ends_a_living_session_as_stop_does(tmp_path, router):
    """SIGINT or SIGTERM to the launcher of ``vantage run --stay``: its agents stop, it exits 0, and
    result.json holds the session's last arrangement."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        out, stderr = tmp_path / signum.name / "out", tmp_path / f"{signum.name}.err"
        launcher = ChildProcess(vantage_command("run", str(SCENARIO), "--stay", "--connect", router, "--session",
                                                f"{SESSION}-{signum.name}", "--out", str(out)), "run",
                                stderr=stderr.open("w"))
        try:
            wait_for(lambda: "the session stays" in stderr.read_text(), "staying line", 120)
            launcher.popen.send_signal(signum)
            assert launcher.popen.wait(60) == 0, stderr.read_text()
        finally:
            launcher.stop()
        written = revisions(out)
        assert written and written[-1]["converged"] and written[-1]["invariants"]["ok"]
