"""``vantage run``: one session of the scenario's task, a negotiation or an object search."""
from __future__ import annotations

import os

from launch.negotiation import run_negotiation
from launch.object_search import run_search
from launch.session import RunOptions
from scene.errors import InputError
from scene.output import check_output_file, check_output_folder
from scene.scenario import load_scenario


def run(scenario_path: str, **options) -> int:
    """Run the scenario with :class:`~launch.session.RunOptions` ``options``; the exit code of the run."""
    options = RunOptions(**options)
    scenario_path = os.path.abspath(scenario_path)  # relative to the caller; the children get it absolute
    check_outputs(options)
    if options.ros2 and options.connect is None:
        raise InputError("vantage run", "--ros2", "give --connect too: the messages go on the router a ROS 2 bridge "
                                                 "is attached to (a run's own router ends with the run)")
    if options.cameras is not None and options.session_id is None:
        raise InputError("vantage run", "--cameras", "give --session too: the cameras started elsewhere join it by its id")
    scenario = load_scenario(scenario_path, agents=options.agents, seed=options.seed, mode=options.mode,
                             protocol=options.protocol)
    if options.secure is not None:
        from launch.secure import check_session_dir

        check_session_dir(options.secure, [camera.id for camera in scenario.cameras], options.connect is None)
    if scenario.spec.task == "search":
        if options.cameras is not None or options.ros2 or options.stay:
            flag = "--cameras" if options.cameras is not None else "--ros2" if options.ros2 else "--stay"
            raise InputError(scenario_path, flag, "not for an object search")
        return run_search(scenario_path, scenario, options)
    return run_negotiation(scenario_path, scenario, options)


def check_outputs(options: RunOptions) -> None:
    """Every path the run will write, checked before anything starts (InputError: exit 2)."""
    out = check_output_folder(options.out, "--out")
    for name in ("result.json", "trace.jsonl") + (("negotiation.rrd", "search.rrd") if options.rerun == "save" else ()):
        check_output_file(out / name, "--out")
    check_output_folder(out / "logs", "--out")
    if options.casebase is not None:
        check_output_folder(options.casebase, "--casebase")
