"""--rerun serve: rerun's web viewer and gRPC proxy from the installed SDK, bound where asked (127.0.0.1 by
default, never every interface), on free ports, ended with the run. (In a browser: issue 31's Playwright
test; here, the servers and their page.)"""
from __future__ import annotations

import re
import socket
import urllib.request

import psutil
import pytest

from conftest import ROOT
from launch.run import run
from launch.served_viewer import ServedViewer

SCENARIO = ROOT / "scenarios" / "multi_target_3cams.yaml"


def _listening(pid: int) -> set[tuple[str, int]]:
    """(address, port) of every TCP socket the process and its children listen on."""
    root = psutil.Process(pid)
    found = set()
    for process in [root, *root.children(recursive=True)]:
        found |= {(c.laddr.ip, c.laddr.port) for c in process.net_connections("tcp") if c.status == psutil.CONN_LISTEN}
    return found


@pytest.mark.parametrize("bind", ["127.0.0.1", "127.0.0.2"])
def test_the_served_viewer_listens_where_asked_and_serves_its_page(bind):
    served = ServedViewer(bind)
    try:
        endpoints = served.endpoints
        assert _listening(served.process.pid) == {(bind, endpoints.grpc_port), (bind, endpoints.web_port)}
        page = urllib.request.urlopen(f"http://{bind}:{endpoints.web_port}/", timeout=10).read().decode()
        assert "<html" in page.lower() and "rerun" in page.lower()
        assert endpoints.browser_url.startswith(f"http://{bind}:{endpoints.web_port}/?url=rerun%2Bhttp%3A%2F%2F{bind}")
    finally:
        served.stop()
    with pytest.raises(OSError):
        socket.create_connection((bind, endpoints.web_port), timeout=2).close()


def test_a_served_run_prints_its_url_and_its_servers_end_with_it(tmp_path, capfd):
    assert run(str(SCENARIO), out=str(tmp_path / "out"), rerun="serve") == 0
    err = capfd.readouterr().err
    found = re.search(r"served at http://127\.0\.0\.1:(\d+)/\?url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1%3A(\d+)%2Fproxy", err)
    assert found, err
    for port in map(int, found.groups()):
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", port), timeout=2).close()
    assert (tmp_path / "out" / "result.json").exists()
