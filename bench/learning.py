"""Case-based learning (thesis 5.4): messages per agent and final coverage on the learning scene with no
learning, an exact repeat, the scene translated by (0.8, 0.6, 0) and rotated 30 deg about z.

    .venv/bin/python bench/learning.py [--mode thesis|coverage]

Every learned run starts from a case base filled by one run of the original scene; every comparison is
against the same scene negotiated without learning, measured in the same invocation.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.launch import run  # noqa: E402

SCENES = {"exact repeat": "learning", "translated (0.8, 0.6, 0)": "learning_translated",
          "rotated 30 deg about z": "learning_rotated"}


def negotiate(name: str, out: Path, casebase: Path, mode: str) -> dict:
    code = run(str(ROOT / "scenarios" / f"{name}.yaml"), out=str(out), casebase=str(casebase), mode=mode)
    result = json.loads((out / "result.json").read_text())
    result["exit"] = code
    return result


def per_agent(result: dict) -> str:
    return " ".join(f"{a['id']}:{sum(a['messages_sent'].values())}" for a in result["agents"])


def main(mode: str) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        learned = folder / "learned"
        first = negotiate("learning", folder / "first", learned, mode)
        rows.append({"case": "no learning", "scene": "learning", **_row(first, None)})
        for label, name in SCENES.items():
            fresh = negotiate(name, folder / f"{name}-fresh", folder / f"{name}-empty", mode)
            casebase = folder / f"{name}-cases"
            shutil.copytree(learned, casebase)  # every variant starts from the same experience
            again = negotiate(name, folder / f"{name}-learned", casebase, mode)
            rows.append({"case": label, "scene": name, **_row(again, fresh)})
    print(f"mode {mode}")
    print(f"{'case':<26}{'messages':>9}{'fewer':>8}{'coverage':>10}{'without':>9}  per agent")
    for row in rows:
        fewer = "" if row["fewer"] is None else f"{row['fewer']:.0%}"
        without = "" if row["coverage_without"] is None else f"{row['coverage_without']:.3f}"
        print(f"{row['case']:<26}{row['messages']:>9}{fewer:>8}{row['coverage']:>10.3f}{without:>9}  {row['per_agent']}")
    return rows


def _row(result: dict, baseline: dict | None) -> dict:
    messages = result["messages"]["total"]
    return {"messages": messages, "coverage": result["coverage"]["all"], "per_agent": per_agent(result),
            "fewer": None if baseline is None else 1 - messages / baseline["messages"]["total"],
            "coverage_without": None if baseline is None else baseline["coverage"]["all"], "exit": result["exit"]}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=("thesis", "coverage"), default="thesis")
    main(parser.parse_args().mode)
