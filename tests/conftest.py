"""Shared helpers: write scenes and scenarios into a temporary folder."""
from __future__ import annotations

import copy
import os
import shutil
import signal
import tempfile
import sys
import time
from pathlib import Path

# one BLAS thread in the test processes too, before numpy loads: two xdist workers on two cores, and
# the simulator's many small products (in-process vantage simulate), were slower with a pool apiece
from launch.process import ONE_THREAD  # noqa: E402 (a module that loads no numpy)

for _name, _value in ONE_THREAD.items():
    os.environ.setdefault(_name, _value)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

# a suite started in the background of a script inherits SIGINT ignored, and so would every launcher its
# tests start (an ignored signal stays ignored across exec): the tests that end a session by SIGINT, as a
# terminal's Ctrl-C does, timed out so. A handler here is reset to the default in each child.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "scenarios"))  # the scene generators (generate.py, step_boxes.py)

OPTICS = {
    "focal_length": 0.012, "aperture": 0.003, "image_distance": 0.01207, "image_min_dim": 0.0048,
    "blur_circle": 0.00001, "pixel_size": 0.00001, "min_edge_pixels": 2,
}

# the unit cube of the analytic tests: vertex k has coordinates from the bits of k
CUBE_VERTICES = np.array([[x, y, z] for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)])
CUBE_FACES = np.array([
    [0, 2, 1], [1, 2, 3],  # z = -0.5
    [4, 5, 6], [5, 7, 6],  # z = +0.5
    [0, 1, 4], [1, 5, 4],  # y = -0.5
    [2, 6, 3], [3, 6, 7],  # y = +0.5
    [0, 4, 2], [2, 4, 6],  # x = -0.5
    [1, 3, 5], [3, 7, 5],  # x = +0.5
])


def pytest_configure(config):
    """SIGTERM (a CI timeout, a kill) stops the session as Ctrl-C does, so that the ``finally`` blocks of
    in-process runs stop their router, scene server and agents: the default action left them running.

    The feature-table cache of the whole session (and of every process it starts, and of every xdist
    worker: they inherit the controller's) is a fresh folder: each bundled scenario's tables are
    computed once per test session, and never come from a user's cache or an earlier session."""
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    os.environ.pop("VANTAGE_NO_CACHE", None)
    if not _is_worker():
        os.environ["VANTAGE_CACHE"] = tempfile.mkdtemp(prefix="vantage-test-cache-")


def pytest_unconfigure(config):
    if not _is_worker():
        shutil.rmtree(os.environ.get("VANTAGE_CACHE", ""), ignore_errors=True)


def _is_worker() -> bool:
    return "PYTEST_XDIST_WORKER" in os.environ


HEAVY = pytest.mark.xdist_group("heavy")
"""Tests of many processes (16 agents, long pauses): ``make test`` runs them one after the other on one
worker, so that two of them never share the two cores."""


def obj_text(objects: dict[str, tuple[np.ndarray, np.ndarray]]) -> str:
    lines, offset = [], 1
    for name, (vertices, faces) in objects.items():
        lines.append(f"o {name}")
        lines += [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in np.asarray(vertices, dtype=float)]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in faces]
        offset += len(vertices)
    return "\n".join(lines) + "\n"


def base_scenario(scene_file: str = "scene.obj") -> dict:
    return {
        "name": "test",
        "seed": 1,
        "scene": {"file": scene_file},
        "cameras": [{
            "id": "cam", "count": 2,
            "range_of_motion": {"min": [-3.0, -3.0, -1.0], "max": [3.0, 3.0, 1.0]},
            "voxel_size": 1.0, "body_radius": 0.05, "optics": copy.deepcopy(OPTICS),
        }],
    }


class ScenarioFactory:
    def __init__(self, folder: Path):
        self.folder = folder

    def scene(self, objects: dict, name: str = "scene.obj") -> Path:
        path = self.folder / name
        path.write_text(obj_text(objects))
        return path

    def scenario(self, data: dict, name: str = "scenario.yaml") -> Path:
        path = self.folder / name
        path.write_text(yaml.safe_dump(data))
        return path


def bundled(name: str) -> dict:
    """A bundled scenario's data, its scene file made absolute: to change and write elsewhere."""
    data = yaml.safe_load((ROOT / "scenarios" / f"{name}.yaml").read_text())
    data["scene"]["file"] = str(ROOT / "scenarios" / data["scene"]["file"])
    return data


def plant_problem(folder: Path, rows: int, cols: int):
    """A plant of ``rows`` x ``cols`` cells (scenarios/generate.py) written into ``folder``, its agents'
    tables computed."""
    from generate import write_plant
    from scene.problem import build_problem
    from scene.scenario import load_scenario

    (folder / "scenes").mkdir()
    problem = build_problem(load_scenario(folder / f"{write_plant(folder, folder / 'scenes', rows, cols)}.yaml"))
    problem.agents_tables()
    return problem


def with_protocol(scenario, protocol: str):
    """A loaded scenario under the negotiation protocol ``protocol`` (``local`` or ``global``)."""
    negotiation = scenario.spec.negotiation.model_copy(update={"protocol": protocol})
    return scenario.model_copy(update={"spec": scenario.spec.model_copy(update={"negotiation": negotiation})})


def write_scenario(folder: Path, data: dict, file_name: str = "scenario.yaml") -> Path:
    path = folder / file_name
    path.write_text(yaml.safe_dump(data))
    return path


def slow_scenario(tmp_path: Path, **negotiation) -> Path:
    """multi_target_3cams with every message delayed 300-400 ms: rounds of a third of a second, time to act
    on a run's processes while it negotiates. ``negotiation`` keys override the file's."""
    data = bundled("multi_target_3cams")
    data["faults"] = [{"kind": "delay", "ms": [300, 400]}]
    data.setdefault("negotiation", {}).update(negotiation)
    return write_scenario(tmp_path, data, "slow.yaml")


def logs_ready(logs: Path, names, deadline: float) -> bool:
    """Whether every process in ``names`` has logged READY in ``logs`` before ``deadline`` (monotonic)."""
    while time.monotonic() < deadline:
        if all((logs / f"{n}.log").exists() and "READY" in (logs / f"{n}.log").read_text() for n in names):
            return True
        time.sleep(0.05)
    return False


def agent_processes(launcher_pid: int) -> dict:
    """camera id -> psutil.Process of each agent under a launcher (a forked agent's title is one string)."""
    import psutil

    agents = {}
    for child in psutil.Process(launcher_pid).children(recursive=True):
        try:
            words = " ".join(child.cmdline()).split()
        except psutil.Error:  # exited meanwhile, or a zombie not yet reaped (a process that ran ensure_bytecode)
            continue
        if "agent" in words and "--id" in words:
            agents[words[words.index("--id") + 1]] = child
    return agents


@pytest.fixture
def factory(tmp_path: Path) -> ScenarioFactory:
    return ScenarioFactory(tmp_path)


@pytest.fixture
def cube_scenario(factory: ScenarioFactory) -> Path:
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    return factory.scenario(base_scenario())


@pytest.fixture(autouse=True)
def no_process_left_behind():
    """Every test must stop what it started: no child process may outlive it."""
    import psutil

    before = {child.pid for child in psutil.Process().children(recursive=True)}
    yield
    deadline = time.monotonic() + 5.0
    while True:
        left = [c for c in psutil.Process().children(recursive=True) if c.pid not in before and c.is_running()
                and c.status() != psutil.STATUS_ZOMBIE]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    for child in left:
        child.kill()
    assert not left, f"processes left behind: {[(c.pid, c.cmdline()) for c in left]}"


@pytest.fixture(scope="session")
def shared_bus():
    """One router for the runs of the whole session whose tests are not about the bus (a run on it is
    a session of its own, apart from the others by its session id): a router started for every run
    cost a process start each. Yields its endpoint."""
    from launch.process import start_bus
    from protocol.transport import lease_for

    bus, endpoint = start_bus("--lease-s", str(lease_for(2.0)), name="shared-bus")
    try:
        yield endpoint
    finally:
        bus.stop()


@pytest.fixture
def router():
    """A real Zenoh router (``vantage bus``) on a free loopback port; yields its endpoint."""
    from launch.process import start_bus

    bus, endpoint = start_bus()
    try:
        yield endpoint
    finally:
        bus.stop()
