"""Logs: every process logs to stderr at the level asked (--log-level, VANTAGE_LOG), Zenoh's own log
included; stdout carries only the lines a launcher reads."""
from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys

import pytest

import launcher
from conftest import ROOT
from protocol import logs


def _bus_output(*options: str, env: dict | None = None) -> tuple[str, str]:
    """(stdout, stderr) of a ``vantage bus`` on a free port, stopped once READY."""
    process = subprocess.Popen([sys.executable, str(ROOT / "launcher.py"), "bus", "--listen", "tcp/127.0.0.1:0",
                                *options], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True, env={**os.environ, **(env or {})})
    try:
        ready = process.stdout.readline()
        os.killpg(process.pid, signal.SIGTERM)
        out, err = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(10)
    return ready + out, err


def test_zenoh_logs_go_to_stderr_and_stdout_keeps_the_ready_line():
    out, err = _bus_output("--log-level", "debug")  # debug: Zenoh says where it listens, at its info level
    assert out.splitlines()[0].startswith("READY bus tcp/127.0.0.1:") and len(out.splitlines()) == 1
    assert "zenoh" in err and "can be reached at" in err and "\x1b[" not in err  # routed, without colours


def test_the_level_comes_from_the_environment_when_not_given():
    _, quiet = _bus_output(env={logs.LOG_ENV: "warning"})
    _, chatty = _bus_output(env={logs.LOG_ENV: "debug"})
    assert "can be reached at" not in quiet and "can be reached at" in chatty


@pytest.mark.parametrize("where", ["before", "after"])
def test_log_level_is_taken_before_or_after_the_command(where, monkeypatch, capsys):
    monkeypatch.setenv(logs.LOG_ENV, "info")  # restored afterwards, whatever main sets
    argv = ["--log-level", "error", "trace", "none.jsonl"] if where == "before" else ["trace", "none.jsonl", "--log-level", "error"]
    launcher.main(argv)
    assert os.environ[logs.LOG_ENV] == "error"  # what the children of a run inherit
    assert logging.getLogger().level == logging.ERROR
    logs.setup("info")


def test_a_user_command_logs_one_plain_line(capsys):
    logs.setup("info")
    logging.getLogger("casebase.store").warning("case base %s: moved aside", "x.sqlite")
    assert capsys.readouterr().err == "vantage: warning: case base x.sqlite: moved aside\n"
