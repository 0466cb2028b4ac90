"""Output paths are safe: a character device, FIFO or socket is written through and stays what it was;
a directory where a file is expected, or a file where a folder is expected, is exit 2 before any work."""
from __future__ import annotations

import json
import os
import socket
import stat
import threading

import psutil
import pytest

import launcher


def _reader(open_stream, chunks: list[bytes]) -> threading.Thread:
    def read():
        with open_stream() as stream:
            chunks.append(stream.read())

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return thread


def _greedy(scenario, out) -> int:
    return launcher.main(["greedy", str(scenario), "--out", str(out)])


def test_a_fifo_is_written_through(cube_scenario, tmp_path, capsys):
    fifo = tmp_path / "result.fifo"
    os.mkfifo(fifo)
    chunks: list[bytes] = []
    reader = _reader(lambda: open(fifo, "rb"), chunks)
    assert _greedy(cube_scenario, fifo) == 0
    reader.join(10)
    assert json.loads(chunks[0])["method"] == "sequential-greedy"
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.fifo", "scenario.yaml", "scene.obj"]


@pytest.mark.skipif(os.geteuid() != 0, reason="making a character device (mknod) needs root")
def test_a_device_is_written_through_and_stays_a_device(cube_scenario, tmp_path, capsys):
    null = tmp_path / "null"
    os.mknod(null, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a /dev/null of the test's own (CI runs as root)
    assert _greedy(cube_scenario, null) == 0
    assert stat.S_ISCHR(null.stat().st_mode) and null.stat().st_rdev == os.makedev(1, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null", "scenario.yaml", "scene.obj"]


def test_a_socket_is_written_through(cube_scenario, tmp_path, capsys):
    path = tmp_path / "result.sock"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(path))
    server.listen(1)
    chunks: list[bytes] = []

    def receive():
        connection, _ = server.accept()
        with connection, connection.makefile("rb") as stream:
            chunks.append(stream.read())

    thread = threading.Thread(target=receive, daemon=True)
    thread.start()
    try:
        assert _greedy(cube_scenario, path) == 0
        thread.join(10)
    finally:
        server.close()
    assert json.loads(chunks[0])["method"] == "sequential-greedy"
    assert stat.S_ISSOCK(path.stat().st_mode)


def test_a_directory_where_a_file_is_expected_is_one_line(cube_scenario, tmp_path, capsys):
    (tmp_path / "out.json").mkdir()
    assert _greedy(cube_scenario, tmp_path / "out.json") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "out.json: --out: is a directory" in err[0]


def test_a_file_where_a_folder_is_expected_stops_the_run_before_anything_starts(cube_scenario, tmp_path, capsys):
    blocker = tmp_path / "out"
    blocker.write_text("a file")
    children = len(psutil.Process().children(recursive=True))
    assert launcher.main(["run", str(cube_scenario), "--out", str(blocker)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out: is not a directory" in err[0]
    assert len(psutil.Process().children(recursive=True)) == children
    assert blocker.read_text() == "a file"


def test_a_directory_where_the_result_goes_stops_the_run(cube_scenario, tmp_path, capsys):
    (tmp_path / "out" / "result.json").mkdir(parents=True)
    assert launcher.main(["run", str(cube_scenario), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "result.json: --out: is a directory" in err[0]
    assert not (tmp_path / "out" / "trace.jsonl").exists()
