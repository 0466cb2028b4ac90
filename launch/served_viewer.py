"""``--rerun serve``: the live negotiation in a browser, from the rerun-sdk installed (its web viewer
ships inside the wheel: no internet needed).

rerun 0.41's ``serve_grpc`` listens on every interface, and the SDK takes no address; its viewer binary
does (``rerun --serve-web --bind``), so the served viewer is that binary as a child process, bound where
asked (127.0.0.1 unless told otherwise), on free ports unless given, stopped with the run and tied to
the launcher (launch/tied.py: it ends with it, SIGKILL included). The run's recording stream connects
to its gRPC proxy like any logging SDK.
"""
from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from launch.process import ChildProcess

GRPC_LINE = re.compile(r"Listening for gRPC connections on (?P<address>\S+?):(?P<port>\d+)")
WEB_LINE = re.compile(r"Hosting a web-viewer at http://(?P<address>[^:/\s]+|\[[^\]]+\]):(?P<port>\d+)")
START_S = 30.0


@dataclass(frozen=True)
class Endpoints:
    bind: str
    grpc_port: int
    web_port: int

    @property
    def grpc_url(self) -> str:
        """What a recording stream connects to."""
        return f"rerun+http://{self._host}:{self.grpc_port}/proxy"

    @property
    def browser_url(self) -> str:
        """What to open in a browser: the web viewer, told where the recording comes from."""
        return f"http://{self._host}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    @property
    def _host(self) -> str:
        host = "127.0.0.1" if self.bind in ("0.0.0.0", "") else "::1" if self.bind == "::" else self.bind
        return f"[{host}]" if ":" in host else host


class ServedViewer:
    """``rerun --serve-web`` bound to ``bind``; its endpoints once both servers listen."""

    def __init__(self, bind: str = "127.0.0.1", web_port: int = 0, grpc_port: int = 0, log: Path | None = None):
        command = [sys.executable, "-m", "launch.tied", _rerun_binary(), "--serve-web", "--bind", bind,
                   "--port", str(grpc_port), "--web-viewer-port", str(web_port), "--hide-welcome-screen"]
        self.process = ChildProcess(command, "rerun-serve", stderr=subprocess.STDOUT, log=log,
                                    env={"NO_COLOR": "1", "RUST_LOG_STYLE": "never"})
        found: dict[str, int] = {}

        def both(line: str) -> bool:  # the two servers say where they listen, in either order
            for name, pattern in (("grpc", GRPC_LINE), ("web", WEB_LINE)):
                if match := pattern.search(line):
                    found[name] = int(match["port"])
            return len(found) == 2

        try:
            self.process.wait_until(both, "gRPC and web-viewer address", START_S)
        except (TimeoutError, RuntimeError):
            self.process.stop()
            raise
        self.endpoints = Endpoints(bind, found["grpc"], found["web"])

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM, then SIGKILL after ``timeout_s``; returns once it has exited (the binary itself: no
        child of it is left)."""
        self.process.stop(timeout_s)


def _rerun_binary() -> str:
    """The viewer binary of the rerun-sdk installed (the ``rerun`` script runs it as a child, which a
    launcher's end would not reach)."""
    import rerun_cli

    return str(Path(rerun_cli.__file__).with_name("rerun"))
