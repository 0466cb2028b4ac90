"""Scaling benchmark: rounds, messages per agent, liveness share, agent memory, start and negotiation
time for 2..64 agents.

    .venv/bin/python bench/scale.py [--agents 2 4 8 16 32 64] [--mode coverage] [SCENARIO]

Each run is a real ``vantage run`` (router, scene server, one process per camera) of a copy of the
scenario with a 600 s negotiation timeout. Messages are the
negotiation's (PINGs and the ACKs answering them are counted apart, as ``liveness``: their number
follows the load of the machine; ``share`` is their part of all messages); the ratio column compares
negotiation messages per agent / N with the smallest run of the same invocation (1.0: linear
growth). ``agent MB`` is the largest peak RSS of an agent process, sampled twice a second; ``start s``
the time from the launch to every agent ready; ``ready CPU`` the most CPU an agent process took from
its start (a fork of the agent template) to READY, as it reports. First, the imports of an exec'd
agent (one started by hand) are measured on their own (CPU seconds and peak RSS, in a fresh
interpreter); last, the peak RSS and ready CPU of the agents holding a yard-sized table (cell_16cams).
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from launch.process import ensure_bytecode  # noqa: E402
from launch.run import run  # noqa: E402
from protocol.exits import EXIT_TERMINATED  # noqa: E402
from protocol.transport import exit_on_sigterm  # noqa: E402


IMPORTS = {"agent": "import launcher, agents.camera_agent, zenoh", "bare": "import numpy, zenoh, pydantic"}
"""What a camera agent process imports, and the issue's reference: its three dependencies alone."""


def _imports(statement: str) -> tuple[float, float]:
    """(CPU seconds, peak RSS MiB) of a fresh interpreter running ``statement``."""
    # VmHWM, not ru_maxrss: that one carries the forking parent's peak across exec
    code = (f"import resource; {statement}; u = resource.getrusage(resource.RUSAGE_SELF); "
            "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]; "
            "print(u.ru_utime + u.ru_stime, hwm)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    cpu, hwm_kib = done.stdout.split()
    return float(cpu), float(hwm_kib) / 1024


def agent_imports(repeat: int = 9) -> dict[str, tuple[float, float]]:
    """Median (CPU seconds, peak RSS MiB) of the agent's imports and of the bare dependencies, measured
    alternately in the same run (the machine is shared: absolute CPU times move by 30% run to run)."""
    ensure_bytecode()  # as a run does before it starts agents
    samples = {name: [] for name in IMPORTS}
    for _ in range(repeat):
        for name, statement in IMPORTS.items():
            samples[name].append(_imports(statement))
    return {name: tuple(float(np.median(column)) for column in zip(*values)) for name, values in samples.items()}


READY_CPU = re.compile(r"^READY agent\S* .*after ([0-9.]+) s of CPU$", re.M)


def ready_cpu(logs: Path) -> tuple[list[float], float]:
    """(each agent's CPU seconds from its start to READY, the agent template's) from a run's logs."""
    def cpu(log: Path) -> float | None:
        found = READY_CPU.search(log.read_text(errors="replace"))
        return float(found.group(1)) if found else None

    agents = [cpu(log) for log in sorted(logs.glob("*.log")) if log.stem.startswith("cam-")]
    template = logs / "agent-template.log"
    return [t for t in agents if t is not None], (cpu(template) if template.exists() else None) or float("nan")


class AgentMemory:
    """Peak RSS of every agent process under this one, sampled until stopped."""

    def __init__(self, every_s: float = 0.5):
        self.peak: dict[int, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, args=(every_s,), daemon=True)
        self._thread.start()

    def _sample(self, every_s: float) -> None:
        me = psutil.Process()
        while not self._stop.wait(every_s):
            for child in me.children(recursive=True):
                try:
                    if " agent " in " ".join(child.cmdline()):
                        self.peak[child.pid] = max(self.peak.get(child.pid, 0), child.memory_info().rss)
                except psutil.Error:
                    continue

    def stop(self) -> float:
        self._stop.set()
        self._thread.join()
        return max(self.peak.values(), default=0) / 2**20


TIMEOUT_S = 600.0
"""The negotiation timeout the bench gives every run: 64 agents on 2 cores negotiate for ~5 minutes,
past the bundled scenarios' 60 s (the goal is 10 minutes)."""


def with_long_timeout(scenario: Path, folder: Path) -> Path:
    """A copy of ``scenario`` in ``folder`` with ``negotiation.timeout_s`` at least TIMEOUT_S."""
    data = yaml.safe_load(scenario.read_text())
    data["scene"]["file"] = str((scenario.parent / data["scene"]["file"]).resolve())
    negotiation = data.setdefault("negotiation", {})
    negotiation["timeout_s"] = max(float(negotiation.get("timeout_s", 60.0)), TIMEOUT_S)
    copy = folder / scenario.name
    copy.write_text(yaml.safe_dump(data))
    return copy


YARD = ROOT / "scenarios" / "cell_16cams.yaml"
"""The yard-sized table of the lean-agent goal: 5,693 candidates x 4 targets, 16 cameras."""


def main(scenario: Path, counts: list[int], mode: str) -> None:
    with tempfile.TemporaryDirectory() as folder:
        _main(with_long_timeout(scenario, Path(folder)), counts, mode)
    yard_memory(mode)


def yard_memory(mode: str) -> None:
    """Peak RSS of an agent holding a yard-sized table (goal <= 100 MiB)."""
    with tempfile.TemporaryDirectory() as out:
        memory = AgentMemory()
        code = run(str(YARD), out=out, mode=mode)
        agent_mb = memory.stop()
        agents_cpu, template_cpu = ready_cpu(Path(out) / "logs")
    print(f"at a yard-sized table ({YARD.name}, 5,693 candidates x 4 targets, 16 agents, exit {code}): agent peak RSS "
          f"{agent_mb:.0f} MiB (goal <= 100 MiB); CPU from start to READY per agent: median "
          f"{np.median(agents_cpu):.3f} s, max {max(agents_cpu):.3f} s (goal <= 0.3 s), forked from a template whose "
          f"imports took {template_cpu:.3f} s once")


def _main(scenario: Path, counts: list[int], mode: str) -> None:
    imports = agent_imports()
    (cpu, rss), (bare_cpu, bare_rss) = imports["agent"], imports["bare"]
    print(f"an exec'd agent's imports: {cpu:.3f} s CPU, {rss:.0f} MiB peak RSS; numpy+zenoh+pydantic alone: "
          f"{bare_cpu:.3f} s, {bare_rss:.0f} MiB; ratio {cpu / bare_cpu:.2f} (medians of 9; a run forks its agents "
          "from a template that has imported, and pays this once)")
    print(f"{'agents':>6} {'exit':>4} {'ok':>3} {'rounds':>6} {'messages':>9} {'per agent':>10} {'ratio':>6} "
          f"{'liveness':>8} {'share':>6} {'agent MB':>8} {'start s':>7} {'negotiation s':>13} {'wall s':>7} "
          f"{'coverage':>8} {'ready CPU':>9}")
    baseline = None
    for n in counts:
        with tempfile.TemporaryDirectory() as out:
            memory = AgentMemory()
            started = time.monotonic()
            code = run(str(scenario), agents=n, out=out, mode=mode)
            wall = time.monotonic() - started
            agent_mb = memory.stop()
            result = json.loads((Path(out) / "result.json").read_text())
            agents_cpu, _ = ready_cpu(Path(out) / "logs")
        liveness = result["messages"]["liveness"]
        negotiation = result["messages"]["total"] - liveness
        per_agent = negotiation / n
        baseline = baseline or per_agent / n
        print(f"{n:>6} {code:>4} {'yes' if result['invariants']['ok'] else 'NO':>3} {result['rounds']:>6} "
              f"{negotiation:>9} {per_agent:>10.1f} {per_agent / n / baseline:>6.2f} {liveness:>8} "
              f"{liveness / max(result['messages']['total'], 1):>6.1%} {agent_mb:>8.0f} "
              f"{result.get('start_time_s', float('nan')):>7.1f} {result['negotiation_time_s']:>13.2f} {wall:>7.1f} "
              f"{result['coverage']['all']:>8.1%} {max(agents_cpu, default=float('nan')):>9.3f}", flush=True)


if __name__ == "__main__":
    exit_on_sigterm(EXIT_TERMINATED)  # a SIGTERM unwinds through the finally blocks that stop every child
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", type=Path, default=ROOT / "scenarios" / "multi_target_3cams.yaml")
    parser.add_argument("--agents", type=int, nargs="+", default=[2, 4, 8, 16, 32, 64])
    parser.add_argument("--mode", choices=("thesis", "coverage"), default="coverage")
    arguments = parser.parse_args()
    main(arguments.scenario, arguments.agents, arguments.mode)
