"""The Vantage command line (``python launcher.py ...`` or ``vantage ...``).

Exit codes: 0 success, 2 bad input (one line: file, field, problem),
3 stopped before convergence, 4 infrastructure failure.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from protocol.exits import (EXIT_BROKEN_PIPE, EXIT_INFRA, EXIT_INPUT, EXIT_INTERRUPTED, EXIT_OK, EXIT_TERMINATED,
                            EXIT_UNCONVERGED)


def version() -> str:
    """The installed version, else the one pyproject.toml beside this file gives (``python launcher.py``)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("vantage")
    except PackageNotFoundError:
        import tomllib

        with open(Path(__file__).resolve().parent / "pyproject.toml", "rb") as stream:
            return tomllib.load(stream)["project"]["version"]


def _problem(scenario_path: str, agents: int | None = None):
    from scene.problem import build_problem
    from scene.scenario import load_scenario

    scenario = load_scenario(scenario_path, agents=agents)
    return build_problem(scenario)


def _compute_tables(problem, coverage: bool) -> None:
    """Every camera entry's table a planner reads, with progress on a terminal: the inspected facets of a
    coverage planner, the full feature table of a thesis one."""
    from launch.status_line import ProgressLine

    problem.tables(coverage, ProgressLine)


def cmd_features(args: argparse.Namespace) -> int:
    from launch.status_line import ProgressLine
    from scene.output import check_output_file, write_feature_table

    check_output_file(args.out, "--out")
    problem = _problem(args.scenario)
    out = Path(args.out)
    theta = problem.scenario.utility.orientation_threshold_deg
    targets = problem.scene.targets
    for entry, model in problem.models.items():
        table = problem.features(entry, progress=ProgressLine(f"features, camera entry {entry}"))
        path = out if len(problem.models) == 1 else out.with_name(f"{out.stem}.entry{entry}{out.suffix}")
        rows = write_feature_table(path, table, targets, theta)
        mu = table.local_utility(problem.scenario.utility.beta)
        best = int(mu.argmax())
        c, t = divmod(best, table.n_targets)
        print(f"{path}: {table.n_candidates} candidates x {table.n_targets} targets x {table.n_faces} facets "
              f"= {rows} rows; best action: candidate {c} at {table.positions[c].round(4).tolist()} "
              f"looking at {targets.names[t]}, utility {mu.flat[best]:.2f}")
    return EXIT_OK


def cmd_evaluate(args: argparse.Namespace) -> int:
    from scene.evaluation import evaluate, read_placements
    from scene.invariants import arrangement_violations, invariants
    from scene.problem import build_problem
    from scene.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    problem = build_problem(scenario)
    placements = read_placements(args.result, scenario, problem.scene.targets.names)
    report = evaluate(problem, placements) | {"invariants": invariants(arrangement_violations(problem, placements))}
    print(json.dumps(report, indent=2))
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    from scene.errors import InputError
    from scene.output import check_output_file
    from viewer.export import load_arrangement, write_cameras_json, write_coverage_ply
    from viewer.gltf import write_gltf
    from viewer.ros2 import write_mcap

    writers = [(path, option, write) for path, option, write in (
        (args.gltf, "--gltf", write_gltf), (args.json, "--json", write_cameras_json),
        (args.ply, "--ply", write_coverage_ply), (args.mcap, "--mcap", write_mcap)) if path]
    if not writers:
        raise InputError("vantage export", "(options)", "nothing to write: give --gltf, --json, --ply or --mcap")
    for path, option, _ in writers:
        check_output_file(path, option)
    arrangement = load_arrangement(args.result, args.scenario, args.agents)
    for path, _, write in writers:
        write(path, arrangement)
        print(f"wrote {path}")
    return EXIT_OK


def cmd_publish(args: argparse.Namespace) -> int:
    from registry.arrangement import read_arrangement
    from scene.camera_ids import with_camera
    from scene.errors import InputError
    from scene.evaluation import Placement
    from scene.problem import build_problem
    from scene.scenario import load_scenario
    from viewer.export import arrangement_of
    from viewer.ros2 import publish

    scenario = load_scenario(args.scenario, agents=args.agents)
    with _bus_session(args) as session:
        poses = [pose for pose in read_arrangement(session, args.session, args.timeout) if pose.position is not None]
        if not poses:
            raise InputError("vantage publish", "--session", f"no camera of session {args.session!r} answers "
                                                            f"with a pose on {_endpoint(args, '--connect')}")
        for pose in poses:  # a camera the file lacks (added to the session, or past --agents): InputError if no entry
            scenario = with_camera(scenario, pose.id)
        problem = build_problem(scenario)
        count = publish(session, arrangement_of(problem, [Placement(p.id, p.position, p.target) for p in poses]))
    print(f"published {count} ROS 2 messages of {len(poses)} cameras of session {args.session}")
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from launch.status_line import ProgressLine
    from launch.sweep import METHODS, parse_counts, sweep
    from scene.errors import InputError

    methods = tuple(m.strip() for m in args.methods.split(","))
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise InputError("--methods", "(value)", f"unknown {', '.join(unknown)}; choose from {', '.join(METHODS)}")
    counts = parse_counts(args.agents)
    result = sweep(args.scenario, counts, methods, args.goal, args.out, args.time_limit, ProgressLine("sweep"))
    for method in methods:
        best = max((r["coverage"] for r in result["rows"] if r["method"] == method and r["coverage"] is not None),
                   default=0.0)
        if args.goal is None:
            print(f"{method}: best coverage {best:.1%} with up to {counts[-1]} cameras")
        elif result["fewest"][method] is None:
            print(f"{method}: no count up to {counts[-1]} reaches {args.goal:.0%} (best {best:.1%})")
        else:
            print(f"{method}: {result['fewest'][method]} cameras reach {args.goal:.0%}")
    failed = [r["agents"] for r in result["rows"]
              if r["method"] == "agents" and r.get("exit") not in (EXIT_OK, EXIT_UNCONVERGED)]
    if failed:
        print(f"agents: {len(failed)} of {len(counts)} runs failed before writing a result (cameras "
              f"{', '.join(map(str, failed))}); each row's note in sweep.json says why")
    print(f"wrote {Path(args.out) / 'sweep.json'} and {Path(args.out) / 'sweep.png'}")
    return EXIT_OK


def cmd_greedy(args: argparse.Namespace) -> int:
    from scene.evaluation import evaluate, objective
    from planning.baselines import greedy_placement
    from scene.output import check_output_file, write_json

    if args.out:
        check_output_file(args.out, "--out")
    from planning.bound import certify

    problem = _problem(args.scenario, args.agents)
    _compute_tables(problem, coverage=True)  # what greedy reads: not the full tables (a plant's: 80 s, 3.6 GB)
    placements = greedy_placement(problem)
    report = evaluate(problem, placements) | {"method": "sequential-greedy"}
    report |= certify(problem, placements, objective(report))
    if args.out:
        write_json(args.out, report)
    print(json.dumps(report, indent=2))
    return EXIT_OK


SERVICES = ("bus", "scene-server", "agent", "agent-template")
"""Commands whose processes a run starts: their log lines carry time, level and module."""
BUS_LEASE_S = 6.0
"""A hand-started router's lease: what a run's own router gets for the default
negotiation.liveness_timeout_s (protocol.transport.lease_for(2.0); tests/test_secure.py checks they agree)."""
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Zenoh's usual port, for a router a user starts by hand; runs and tests always pick a free port."""


def cmd_bus(args: argparse.Namespace) -> int:
    from protocol.bus import main as bus_main

    return bus_main(_endpoint(args, "--listen"), args.lease_s, _zenoh_config(args, "router"), args.connect)


def _bus_session(args: argparse.Namespace):
    """A session on the router of ``--connect``, as the launcher's identity (``--secure``)."""
    from protocol.transport import client_config, open_session

    connect = _endpoint(args, "--connect")
    return open_session(client_config(connect, config_file=_zenoh_config(args, "launcher")), connect)


def cmd_registry(args: argparse.Namespace) -> int:
    from protocol import keys
    from registry.arrangement import Pose
    from registry.registry import answers, list_agents

    with _bus_session(args) as session:
        records = list_agents(session, args.session, timeout_s=args.timeout)  # the live ones: their poses count
        poses = {(pose.session, pose.id): pose for pose in answers(session, keys.pose(args.session), Pose, args.timeout)}
    if args.json:
        print(json.dumps([record.model_dump() | ({"pose": poses[(record.session, record.id)].model_dump()}
                                                 if (record.session, record.id) in poses else {})
                          for record in records], indent=2))
        return EXIT_OK
    print(f"{'session':<14}{'agent':<12}{'pid':>8}  {'host':<16}{'up':>8}  {'status':<12}{'round':>5}  pose")
    for record in records:
        pose = poses.get((record.session, record.id))
        where = "-" if pose is None or pose.position is None else (
            f"{[round(v, 3) for v in pose.position]} looking at {pose.target}")
        print(f"{record.session:<14}{record.id:<12}{record.pid:>8}  {record.host:<16}"
              f"{time.time() - record.started:>7.1f}s  {pose.status if pose else '-':<12}"
              f"{pose.round if pose else '-':>5}  {where}")
    print(f"{len(records)} live agent(s)")
    return EXIT_OK


def cmd_stop(args: argparse.Namespace) -> int:
    from registry.arrangement import request_stop
    from registry.registry import list_agents
    from scene.errors import InputError

    with _bus_session(args) as session:
        live = list_agents(session, args.session, timeout_s=args.timeout)
        if not live:
            raise InputError("vantage stop", "--session",
                             f"no live agent in session {args.session!r} on {_endpoint(args, '--connect')}")
        request_stop(session, args.session)
    print(f"asked the {len(live)} agent(s) of session {args.session} to stop")
    return EXIT_OK


def cmd_event(args: argparse.Namespace) -> int:
    from launch.event_command import event_of, send_event

    event = event_of(args)
    with _bus_session(args) as session:
        print(send_event(session, args.session, event, args.timeout))
    return EXIT_OK


def cmd_result(args: argparse.Namespace) -> int:
    from registry.arrangement import read_arrangement
    from scene.errors import InputError
    from scene.output import check_output_file, write_json

    check_output_file(Path(args.out), "--out")
    with _bus_session(args) as session:
        poses = read_arrangement(session, args.session, args.timeout)
    if not poses:
        raise InputError("vantage result", "--session",
                         f"no camera of session {args.session!r} answers on {_endpoint(args, '--connect')}")
    agents = [pose.model_dump(exclude={"session"}) for pose in poses]
    write_json(Path(args.out), {"session": args.session, "converged": all(p.status == "final" for p in poses),
                                "agents": agents})
    final = sum(pose.status == "final" for pose in poses)
    print(f"wrote {args.out}: {len(poses)} camera(s) of session {args.session}, {final} final")
    return EXIT_OK


def _task(args: argparse.Namespace) -> str:
    """The scenario's task, read with the same overrides the process will apply (a fault may name a
    camera that only ``--agents`` creates)."""
    from scene.scenario import load_scenario

    return load_scenario(args.scenario, agents=args.agents, seed=args.seed, mode=args.mode).spec.task


def cmd_scene_server(args: argparse.Namespace) -> int:
    if _task(args) == "search":
        from search.service import main as search_server_main

        return search_server_main(args.scenario, _endpoint(args, "--connect"), args.session, args.agents, args.seed,
                                  _zenoh_config(args, "scene-server"))
    from scene.server import main as server_main

    return server_main(args.scenario, _endpoint(args, "--connect"), args.session, args.agents, args.seed, args.mode,
                       _zenoh_config(args, "scene-server"), warm_events=args.stay)


def cmd_agent(args: argparse.Namespace) -> int:
    if _task(args) == "search":
        from agents.search_agent import main as search_main

        return search_main(args.scenario, args.id, _endpoint(args, "--connect"), args.session, args.agents, args.seed,
                           _zenoh_config(args, args.id))
    from agents.camera_agent import main as agent_main

    return agent_main(args.scenario, args.id, _endpoint(args, "--connect"), args.session, args.agents, args.seed,
                      args.mode, _zenoh_config(args, args.id), args.casebase, args.join, args.protocol,
                      stay=not args.exit_when_final)


def cmd_agent_template(args: argparse.Namespace) -> int:
    from launch.template import main as template_main

    return template_main(args.socket_fd, args.preload, main)


def cmd_run(args: argparse.Namespace) -> int:
    from launch.run import run

    code = run(args.scenario, agents=args.agents, seed=args.seed, out=args.out, connect=_endpoint(args, "--connect"),
               config_file=args.zenoh_config, secure=args.secure, mode=args.mode, protocol=args.protocol,
               casebase=args.casebase, rerun=args.rerun, session_id=args.session,
               cameras=None if args.cameras is None else tuple(p.strip() for p in args.cameras.split(",") if p.strip()),
               ros2=args.ros2, bind=args.bind, web_port=args.web_port, grpc_port=args.grpc_port, stay=args.stay)
    result = Path(args.out) / "result.json"
    if result.exists() and code in (EXIT_OK, EXIT_UNCONVERGED):
        summary = json.loads(result.read_text())
        if summary.get("task") == "search":
            found = f"found by {summary['found_by']} after {summary['time_s']:.1f} s" if summary["found"] else "not found"
            print(f"{found}, {summary['actions']} looks by the team, {summary['moves']} moves, "
                  f"{summary['messages']['total']} messages; wrote {result} and {result.with_name('trace.jsonl')}")
            return code
        bound = f" (no arrangement of these cameras exceeds {summary['bound']:.1%})" if summary.get("bound") else ""
        print(f"{'converged' if summary['converged'] else 'stopped'} after {summary['rounds']} rounds, "
              f"{summary['messages']['total']} messages, {_coverage_words(summary)}{bound}, "
              f"global utility {summary['global_utility']:.2f}; wrote {result} and {result.with_name('trace.jsonl')}")
    return code


def _coverage_words(summary: dict) -> str:
    """A result's coverage for its summary line, and its weighted coverage if its targets are weighted."""
    weighted = f", weighted {summary['weighted_coverage']:.1%}" if "weighted_coverage" in summary else ""
    return f"coverage {summary['coverage']['all']:.1%}{weighted}"


def cmd_simulate(args: argparse.Namespace) -> int:
    from launch.simulation import run_simulation
    from launch.status_line import ProgressLine

    code = run_simulation(args.scenario, args.out, args.agents, args.seed, args.mode, args.latency_ms, args.drop,
                          progress=ProgressLine, protocol=args.protocol)
    summary = json.loads((Path(args.out) / "result.json").read_text())
    print(f"simulated: {'converged' if summary['converged'] else 'stopped'} after {summary['rounds']} rounds "
          f"(the last move in round {summary['last_move_round']}), {summary['messages']['total']} messages, {_coverage_words(summary)}; "
          f"{summary['virtual_negotiation_time_s']:.2f} s of virtual time in {summary['wall_time_s']:.2f} s; "
          f"wrote {Path(args.out) / 'result.json'} and {Path(args.out) / 'trace.jsonl'}")
    return code


def _latency(text: str):
    from launch.simulation import Latency

    try:
        return Latency.parse(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def cmd_certs(args: argparse.Namespace) -> int:
    from launch.secure import export_bundle, write_session_dir
    from scene.errors import InputError
    from scene.scenario import load_scenario

    if args.export is not None:
        if args.to is None:
            raise InputError("--export", "(options)", "give --to BUNDLE_DIR, the folder to copy them to")
        names = [name.strip() for name in args.export.split(",") if name.strip()]
        written = export_bundle(args.dir, names, args.to)
        print(f"wrote {len(written)} files for {', '.join(names)} to {args.to} (the CA's certificate, not its key); "
              f"copy that folder to their machine and give it as --secure")
        return EXIT_OK
    if args.scenario is None:
        raise InputError("vantage certs", "--scenario", "required: the scenario whose cameras get certificates")

    scenario = load_scenario(args.scenario, agents=args.agents)
    hosts = [host.strip() for host in (args.hosts or "").split(",") if host.strip()]
    names = write_session_dir(args.dir, [camera.id for camera in scenario.cameras], hosts, args.scenario,
                              _listening_groups(scenario))
    print(f"wrote a CA and {len(names)} certificates with their Zenoh configurations to {args.dir}: {', '.join(names)}")
    print(f"run it on this machine with: vantage run {args.scenario} --secure {args.dir}")
    return EXIT_OK


def _listening_groups(scenario) -> dict[str, tuple[str, list[str]]] | None:
    """Under the local protocol, each camera's group and the groups it hears, from the neighbour graph (the
    feature tables: computed here if no cache holds them), for the access list; None under global."""
    if scenario.spec.negotiation.protocol != "local":
        return None
    from protocol import keys
    from scene.neighbours import neighbour_graph
    from scene.problem import build_problem

    entries = neighbour_graph(build_problem(scenario)).entries
    return {camera.id: keys.groups_of(camera.entry, entries) for camera in scenario.cameras}


def cmd_objects(args: argparse.Namespace) -> int:
    from scene.model import describe_objects

    rows = describe_objects(args.file, args.units)
    if args.json:
        print(json.dumps(rows, indent=2))
        return EXIT_OK
    width = max(len("object"), *(len(row["name"]) for row in rows))
    print(f"{'object':<{width}} {'triangles':>10} {'vertices':>10} {'closed':>6}  bounds (m)")
    for row in rows:
        bounds = "-" if row["bounds"] is None else " .. ".join(
            "(" + ", ".join(f"{v:.4g}" for v in corner) + ")" for corner in row["bounds"])
        print(f"{row['name']:<{width}} {row['triangles']:>10} {row['vertices']:>10} {'yes' if row['closed'] else 'no':>6}  {bounds}")
    return EXIT_OK


def cmd_casebase(args: argparse.Namespace) -> int:
    import datetime

    from casebase.store import CaseBase
    from scene.errors import InputError

    folder = Path(args.folder)
    files = [folder] if folder.is_file() else sorted(folder.glob("*.sqlite")) if folder.is_dir() else None
    if files is None:
        raise InputError(folder, "(folder)", "no such case base folder or file")

    def when(stamp):
        return "-" if stamp is None else datetime.datetime.fromtimestamp(stamp).strftime("%Y-%m-%d %H:%M")

    rows = []  # every file read before anything is printed: a bad one is one line, not half a table
    for path in files:
        base = CaseBase(path, writable=False)
        try:
            rows += [(path.stem, case) for case in base.cases()]
        finally:
            base.close()
    print(f"{'case base':<14} {'case':>4} {'stored':<16} {'targets':<28} {'objects':>7} {'coverage':>8} "
          f"{'messages':>8} {'last recalled':<16} {'saved':>5}")
    for stem, case in rows:
        targets = ",".join(case.signature.targets) or "(not recorded)"
        coverage = "-" if case.coverage is None else f"{case.coverage:.1%}"
        print(f"{stem:<14} {case.case_id:>4} {when(case.created):<16} {targets[:28]:<28} "
              f"{len(case.signature.names):>7} {coverage:>8} {'-' if case.messages is None else case.messages:>8} "
              f"{when(case.recalled):<16} {'-' if case.saved is None else case.saved:>5}")
    return EXIT_OK


def cmd_trace(args: argparse.Namespace) -> int:
    from launch.recorder import read_trace
    from protocol.trace import table

    from scene.evaluation import revisions_beside

    for row in table(read_trace(args.trace), revisions_beside(args.trace)):
        print(row)
    return EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    from launch.recorder import read_trace
    from scene.errors import InputError
    from scene.output import check_output_file
    from viewer.replay import replay
    from viewer.snapshot import write_png

    if args.rrd is None and args.rerun != "serve":
        raise InputError("vantage replay", "--rrd", "give --rrd FILE to write, or --rerun serve to serve it")
    if args.rerun == "serve":
        return _serve_replay(args)
    check_output_file(args.rrd, "--rrd")
    if args.png:
        check_output_file(args.png, "--png")
    log = replay(read_trace(args.trace), args.trace, args.rrd, args.scenario, args.agents, args.seed, args.mode)
    print(f"wrote {args.rrd}: {len(log.intentions)} cameras; open it with: rerun {args.rrd}")
    if args.png:
        write_png(log, args.png)
        print(f"wrote {args.png}")
    return EXIT_OK


def _serve_replay(args: argparse.Namespace) -> int:
    """vantage replay --rerun serve: the recording of a past run served to a browser until SIGINT/SIGTERM."""
    from launch.recorder import read_trace
    from launch.served_viewer import ServedViewer
    from protocol.transport import exit_on_sigterm, wait_for_signal
    from viewer.recording import LiveView
    from viewer.replay import replayed_problem

    messages = read_trace(args.trace)
    problem, session = replayed_problem(messages, args.trace, args.scenario, args.agents, args.seed, args.mode)
    exit_on_sigterm()
    served = ServedViewer(args.bind, args.web_port, args.grpc_port)
    try:
        view = LiveView(problem, session, served.endpoints.grpc_url)
        view.feed(messages)
        view.finish()  # the proxy keeps it for every browser that connects
        print(f"SERVING {served.endpoints.browser_url} (Ctrl-C to stop)", flush=True)
        wait_for_signal()
    except KeyboardInterrupt:
        pass
    finally:
        served.stop()
    return EXIT_OK


def _serve_flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bind", default="127.0.0.1", metavar="ADDRESS",
                        help="with --rerun serve: the address its servers listen on (default 127.0.0.1)")
    parser.add_argument("--web-port", type=_port, default=0, help="with --rerun serve: the web viewer's port (default: a free one)")
    parser.add_argument("--grpc-port", type=_port, default=0, help="with --rerun serve: the gRPC proxy's port (default: a free one)")


def _overrides(parser: argparse.ArgumentParser) -> None:
    """Flags that override the scenario file; every process of a run gets the same ones."""
    parser.add_argument("--agents", type=int, help="override the count of the first camera entry")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--mode", choices=("thesis", "coverage"), help="override utility.mode")
    parser.add_argument("--protocol", choices=("local", "global"), help="override negotiation.protocol")


def _cache_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-cache", action="store_true",
                        help="compute feature tables afresh, without the table cache (scene/table_cache.py)")


def _transport(parser: argparse.ArgumentParser) -> None:
    """How a process reaches the bus: a Zenoh config of the user's, or a secure session's directory."""
    how = parser.add_mutually_exclusive_group()
    how.add_argument("--zenoh-config", help="JSON5 Zenoh config to start from (TLS, access control)")
    how.add_argument("--secure", metavar="DIR", help="mTLS with this process's certificate and the access list "
                                                     "from DIR (made by vantage certs); endpoints are tls/")


def _bus_client(parser: argparse.ArgumentParser, session: bool = True) -> None:
    parser.add_argument("--connect", help=f"router endpoint (default {DEFAULT_ENDPOINT}, tls/ with --secure)")
    if session:
        parser.add_argument("--session", default="default", help="session id to join")
    _transport(parser)


def _zenoh_config(args: argparse.Namespace, identity: str) -> str | None:
    """The Zenoh config file a command starts from: ``--zenoh-config``, or its identity's in ``--secure``."""
    if getattr(args, "secure", None) is None:
        return args.zenoh_config
    from launch.process import LAUNCHER_PID
    from launch.secure import config_path

    # a child of vantage run: its launcher checked every certificate before it started anything
    return config_path(args.secure, identity, check_expiry=LAUNCHER_PID not in os.environ)


def _endpoint(args: argparse.Namespace, flag: str) -> str | None:
    """``--connect``/``--listen`` as given, else the default one (tls/ for a secure session); a plain
    endpoint with ``--secure`` is refused (exit 2): the router would refuse it anyway, with less to say."""
    endpoint = getattr(args, flag.lstrip("-"))
    secure = getattr(args, "secure", None) is not None
    if endpoint is None:
        return None if flag == "--connect" and args.command == "run" else (
            DEFAULT_ENDPOINT.replace("tcp/", "tls/") if secure else DEFAULT_ENDPOINT)
    if secure and not endpoint.startswith("tls/"):
        from scene.errors import InputError

        raise InputError(endpoint, flag, "a secure session is reached over tls/ only (e.g. tls/HOST:7447)")
    return endpoint


def cmd_optimum(args: argparse.Namespace) -> int:
    from scene.evaluation import evaluate
    from planning.exhaustive import solve_thesis
    from planning.instance import actions_in_file, instance_of, placements_of
    from launch.status_line import Countdown
    from planning.optimum import solve_coverage

    problem = _problem(args.scenario, args.agents)
    starts = [actions_in_file(problem, path) for path in args.start or ()]  # bad input before the long work
    _compute_tables(problem, coverage=args.objective != "thesis")
    if args.objective == "thesis":
        solution = solve_thesis(problem)
        placements, extra = solution.placements, {"objective": "thesis", "global_utility_optimum": solution.value,
                                                  "solve_time_s": round(solution.seconds, 3),
                                                  "evaluated": solution.evaluated, "enumeration": solution.enumeration}
    else:
        with Countdown(f"optimum (HiGHS, at most {args.time_limit:g} s)", args.time_limit):
            solution = solve_coverage(instance_of(problem), time_limit_s=args.time_limit, starts=starts, gap=args.gap)
        placements = placements_of(problem, solution.actions)
        extra = {"objective": "coverage", "optimal": solution.optimal, "gap": solution.gap, "bound": solution.bound,
                 "bound_method": solution.bound_method, "facet_groups": solution.groups,
                 "actions_kept": solution.actions_kept,
                 "solve_time_s": round(solution.seconds, 3)}
    report = evaluate(problem, placements)
    shown = ("agents", "coverage", "weighted_coverage", "weights", "global_utility")
    print(json.dumps({key: report[key] for key in shown if key in report} | extra, indent=2))
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    from launch.benchmark import learning_rows, scenario_rows, thesis_row, write
    from scene.output import check_output_folder
    from scene.scenario import scenario_files

    check_output_folder(args.out, "--out")
    root = Path(__file__).resolve().parent
    paths = [Path(p) for p in args.scenarios] or scenario_files(root / "scenarios")
    rows = []
    for path in paths:
        rows += scenario_rows(path, progress=lambda line: print(line, file=sys.stderr, flush=True))
    thesis = [row for row in map(thesis_row, paths) if row is not None]
    learning = ({mode: learning_rows(mode) for mode in ("thesis", "coverage")}
                if any(path.stem == "learning" for path in paths) else None)
    docs = root / "docs" / "results.md" if args.docs else None
    write(rows, Path(args.out), docs, thesis, learning)
    print((Path(args.out) / "bench.md").read_text(), end="")
    return EXIT_OK


class _Parser(argparse.ArgumentParser):
    """Bad arguments are one line and exit 2, as every other bad input (argparse prints its usage first)."""

    def error(self, message: str):
        self.exit(EXIT_INPUT, f"vantage: error: {self.prog}: {message} (see {self.prog} --help)\n")


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _seconds(text: str) -> float:
    """A time limit or timeout: a positive, finite number of seconds."""
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number of seconds")
    return value


def _weight(text: str) -> float:
    """A target's weight: a finite number >= 0."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a weight (a number >= 0)")
    return value


def _triple(text: str) -> tuple[float, float, float]:
    """``x,y,z``: three finite numbers."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,Z (three numbers, comma-separated)")
    return tuple(_number(part) for part in parts)


def _negative_lists_attached(argv: list[str]) -> list[str]:
    """``argv`` with ``--opt -0.4,0.3,0`` written ``--opt=-0.4,0.3,0``: argparse reads a value that starts
    with a minus sign as an option unless it is one number, so ``--translate -0.4,0.3,0`` was refused."""
    attached: list[str] = []
    for arg in argv:
        previous = attached[-1] if attached else ""
        if (previous.startswith("--") and "=" not in previous and len(arg) > 1 and arg[0] == "-"
                and (arg[1].isdigit() or arg[1] == ".") and "," in arg):
            attached[-1] = f"{previous}={arg}"
        else:
            attached.append(arg)
    return attached


def parse_arguments(argv: list[str] | None) -> argparse.Namespace:
    """The command line ``argv`` (sys.argv's by default), parsed; SystemExit if argparse refuses it."""
    return build_parser().parse_args(_negative_lists_attached(sys.argv[1:] if argv is None else argv))


def _port(text: str) -> int:
    """A TCP port, 0 for a free one."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number (0 to 65535)")
    return value


def _share_below_one(text: str) -> float:
    """A relative gap or a probability of loss: a share in [0, 1)."""
    value = _number(text)
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a share in [0, 1)")
    return value


def _goal(text: str) -> float:
    """A coverage goal: a share in (0, 1]."""
    value = _number(text)
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a share in (0, 1]")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vantage", description="Plan where cameras go to inspect target objects.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                     description="in the order a user meets them: a run, what to do with its "
                                                 "results, the planners, then the services a run starts")

    _run_command(commands)
    _result_commands(commands)
    _planner_commands(commands)
    _service_commands(commands)
    _log_level(parser, None)
    for command in commands.choices.values():  # before or after the command's name, as a user types it
        _log_level(command, argparse.SUPPRESS)
    return parser


def _log_level(parser: argparse.ArgumentParser, default) -> None:
    from protocol.logs import LEVELS, LOG_ENV

    parser.add_argument("--log-level", choices=LEVELS, default=default,
                        help=f"how much every process of the command logs on stderr (default: ${LOG_ENV}, else info)")


def _run_command(commands) -> None:
    """vantage run: a negotiation end to end."""
    run = commands.add_parser("run", help="negotiate a placement: bus, scene server and one process per camera")
    run.add_argument("scenario")
    _overrides(run)
    run.add_argument("--out", default="out", help="folder for result.json and trace.jsonl (default out/)")
    run.add_argument("--casebase", help="folder of the agents' case bases (default OUT/casebase)")
    run.add_argument("--connect", help="join this existing router instead of starting one")
    _transport(run)
    run.add_argument("--session", help="session id (default: a fresh one); cameras join it with vantage agent --join")
    run.add_argument("--cameras", metavar="ID[,ID...]",
                     help="start only these cameras' agents (ids or patterns such as 'cell1-*'); the scenario's others "
                          "are started on other hosts (vantage agent --session S, each on its host's router) and "
                          "reported from the bus; needs --session")
    run.add_argument("--ros2", action="store_true",
                     help="publish the final arrangement as ROS 2 messages (CDR) on the --connect router, on the keys "
                          "zenoh-bridge-ros2dds maps ROS 2 topics to (docs/operations.md)")
    run.add_argument("--rerun", choices=("off", "save", "spawn", "serve"), default="off",
                     help="save OUT/negotiation.rrd, spawn a live rerun viewer, or serve one to a browser for as long "
                          "as the run lasts (its URL is printed; default off)")
    run.add_argument("--stay", action="store_true",
                     help="a living session: the agents stay after convergence and follow the session; result.json "
                          "is written again at every new arrangement, until vantage stop --session, SIGINT or SIGTERM")
    _serve_flags(run)
    _cache_flag(run)
    run.set_defaults(handler=cmd_run)

    simulate = commands.add_parser("simulate", help="every camera's negotiation in one process, on a virtual clock")
    simulate.add_argument("scenario")
    _overrides(simulate)
    simulate.add_argument("--latency-ms", type=_latency, default="1", metavar="MEAN[,JITTER]",
                          help="delivery latency of each message, milliseconds: MEAN plus up to JITTER (default 1)")
    simulate.add_argument("--drop", type=_share_below_one, default=0.0, help="probability that a delivery is lost")
    simulate.add_argument("--out", default="out", help="folder for result.json and trace.jsonl (default out/)")
    _cache_flag(simulate)
    simulate.set_defaults(handler=cmd_simulate)


def _result_commands(commands) -> None:
    """What to do with a run's results, and what a scene or case base holds."""
    casebase = commands.add_parser("casebase", help="what a case base holds: scenes, when, coverage, messages saved")
    casebase.add_argument("folder", help="a case base folder (a run's OUT/casebase, or --casebase) or one .sqlite")
    casebase.set_defaults(handler=cmd_casebase)

    objects = commands.add_parser("objects", help="what a scene file holds: names, sizes, bounds, closed or not")
    objects.add_argument("file", help="a scene file: .obj .stl .ply .glb .gltf .off .dxf .step .stp")
    objects.add_argument("--units", choices=("m", "cm", "mm", "in", "ft"), help="the unit of a file without units (default m)")
    objects.add_argument("--json", action="store_true", help="print the rows as JSON")
    objects.set_defaults(handler=cmd_objects)

    trace = commands.add_parser("trace", help="print a trace.jsonl as thesis table 5.7")
    trace.add_argument("trace")
    trace.set_defaults(handler=cmd_trace)

    replay = commands.add_parser("replay", help="rebuild the rerun recording of a past run from its trace")
    replay.add_argument("trace", help="trace.jsonl of the run (its result.json beside it names the scenario)")
    replay.add_argument("--rrd", help="recording to write")
    replay.add_argument("--rerun", choices=("serve",), help="serve the recording to a browser until Ctrl-C (prints SERVING URL)")
    _serve_flags(replay)
    replay.add_argument("--scenario", help="the run's scenario, if no result.json is beside the trace")
    _overrides(replay)
    replay.add_argument("--png", help="also write the overview and final camera views as one PNG")
    _cache_flag(replay)
    replay.set_defaults(handler=cmd_replay)

    evaluate = commands.add_parser("evaluate", help="recompute utilities and coverage of a placement in a result file")
    evaluate.add_argument("scenario")
    evaluate.add_argument("result", help="JSON file with agents[].id/position/target")
    _cache_flag(evaluate)
    evaluate.set_defaults(handler=cmd_evaluate)

    export = commands.add_parser("export", help="a result's cameras as glTF, camera JSON (OpenCV poses, K), PLY or ROS 2 MCAP")
    export.add_argument("result", help="result.json of vantage run (or of greedy/optimum, with --scenario)")
    export.add_argument("--gltf", help="write the scene, cameras, frusta and coverage colours as .glb")
    export.add_argument("--json", help="write each camera's world_from_camera, K, image size and facets")
    export.add_argument("--ply", help="write the target facets with their camera counts as .ply")
    export.add_argument("--mcap", help="write ROS 2 messages (poses, camera infos, scene markers, /tf_static) as .mcap "
                                       "(Foxglove, ros2 bag)")
    export.add_argument("--scenario", help="the scenario, if the result does not name one (default: the run's)")
    export.add_argument("--agents", type=int, help="with --scenario: override the count of the first camera entry")
    _cache_flag(export)
    export.set_defaults(handler=cmd_export)

    features = commands.add_parser("features", help="write the per-action, per-facet feature table (thesis table 4.1)")
    features.add_argument("scenario")
    features.add_argument("--out", required=True, help="output file: .csv (one row per action and facet) or .npz")
    _cache_flag(features)
    features.set_defaults(handler=cmd_features)


def _planner_commands(commands) -> None:
    """The centralised planners and the comparisons of methods."""
    greedy = commands.add_parser("greedy", help="centralised sequential greedy placement (a baseline)")
    greedy.add_argument("scenario")
    greedy.add_argument("--agents", type=int, help="override the count of the first camera entry")
    greedy.add_argument("--out", help="also write the placement as JSON here")
    _cache_flag(greedy)
    greedy.set_defaults(handler=cmd_greedy)

    sweep = commands.add_parser("sweep", help="coverage against the number of cameras, by each method")
    sweep.add_argument("scenario")
    sweep.add_argument("--agents", default="1..4", help="counts of the first camera entry: A..B or A,B,C (default 1..4)")
    sweep.add_argument("--methods", default="agents,greedy,optimum", help="comma list of agents, greedy, optimum")
    sweep.add_argument("--goal", type=_goal, help="coverage share to reach, e.g. 0.9")
    sweep.add_argument("--time-limit", type=_seconds, default=120.0, help="HiGHS time limit per optimum, seconds")
    sweep.add_argument("--out", default="out/sweep", help="folder for sweep.json, sweep.png and each row's result")
    _cache_flag(sweep)
    sweep.set_defaults(handler=cmd_sweep)

    optimum = commands.add_parser("optimum", help="the best placement: exact MILP (coverage) or exhaustive (thesis)")
    optimum.add_argument("scenario")
    optimum.add_argument("--agents", type=int, help="override the count of the first camera entry")
    optimum.add_argument("--objective", choices=("coverage", "thesis"), default="coverage")
    optimum.add_argument("--time-limit", type=_seconds, default=60.0, help="time limit of the whole solve, seconds")
    optimum.add_argument("--gap", type=_share_below_one, default=0.0,
                         help="stop once the arrangement is proven within this share of the optimum (default 0: prove it)")
    optimum.add_argument("--start", action="append", metavar="RESULT",
                         help="also start from this result's arrangement (e.g. a run's result.json); repeatable")
    _cache_flag(optimum)
    optimum.set_defaults(handler=cmd_optimum)

    bench = commands.add_parser("bench", help="every placement method on bundled scenarios, as one table")
    bench.add_argument("scenarios", nargs="*", help="scenario files (default: every bundled one)")
    bench.add_argument("--out", default="out/bench", help="folder for bench.csv and bench.md")
    bench.add_argument("--docs", action="store_true", help="also regenerate docs/results.md")
    _cache_flag(bench)
    bench.set_defaults(handler=cmd_bench)


def _service_commands(commands) -> None:
    """The services a run starts (and certificates for a secure one); each can be started by hand."""
    certs = commands.add_parser("certs", help="a CA, certificates and access lists for a secure session (--secure)")
    certs.add_argument("dir", help="folder to write them to (a CA already there is reused)")
    certs.add_argument("--scenario", help="the scenario whose cameras get certificates (not with --export)")
    certs.add_argument("--agents", type=int, help="override the count of the first camera entry")
    certs.add_argument("--hosts", help="names or addresses the router is reached by, beside 127.0.0.1 and localhost "
                                       "(comma list)")
    certs.add_argument("--export", metavar="NAME[,NAME...]",
                       help="copy these processes' files from DIR (and the CA's certificate, never its key) to --to")
    certs.add_argument("--to", metavar="BUNDLE_DIR", help="with --export: the folder to copy them to")
    certs.set_defaults(handler=cmd_certs)

    bus = commands.add_parser("bus", help="run the Zenoh router that carries a session's messages")
    bus.add_argument("--listen", help=f"endpoint to listen on (default {DEFAULT_ENDPOINT}, tls/ with --secure)")
    bus.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                     help="another router to join (repeatable): routers so joined form one bus, each host's "
                          "processes attached to their own")
    bus.add_argument("--lease-s", type=_seconds, default=BUS_LEASE_S,
                     help=f"Zenoh link lease, seconds (default {BUS_LEASE_S:g}: 3 x the default liveness timeout, "
                          "the lease a run gives its own router)")
    _transport(bus)
    bus.set_defaults(handler=cmd_bus)

    registry = commands.add_parser("registry", help="list the live agents known to a router")
    _bus_client(registry, session=False)
    registry.add_argument("--session", default="*", help="only this session (default: all)")
    registry.add_argument("--timeout", type=_seconds, default=2.0, help="seconds to wait for answers")
    registry.add_argument("--json", action="store_true", help="print the records as JSON")
    registry.set_defaults(handler=cmd_registry)

    stop = commands.add_parser("stop", help="end a living session (vantage run --stay, hand-started agents)")
    _bus_client(stop, session=False)
    stop.add_argument("--session", required=True, help="the session to stop")
    stop.add_argument("--timeout", type=_seconds, default=2.0, help="seconds to wait for the agents' answers")
    stop.set_defaults(handler=cmd_stop)

    event = commands.add_parser("event", help="change a living session: move, add or remove an object, stop or add "
                                              "a camera (the cameras it touches renegotiate, the rest stay)")
    _bus_client(event, session=False)
    event.add_argument("--session", required=True, help="the session to change")
    event.add_argument("--timeout", type=_seconds, default=60.0, help="seconds to wait for the outcome")
    from launch.event_command import add_event_kinds

    add_event_kinds(event, _triple, _weight)
    event.set_defaults(handler=cmd_event)

    result = commands.add_parser("result", help="write a live session's arrangement, as its cameras answer for it")
    _bus_client(result, session=False)
    result.add_argument("--session", required=True, help="the session whose arrangement to write")
    result.add_argument("--out", required=True, help="JSON file to write (agents[].id/position/target, as vantage "
                                                     "evaluate and export read)")
    result.add_argument("--timeout", type=_seconds, default=2.0, help="seconds to wait for the cameras' answers")
    result.set_defaults(handler=cmd_result)

    publish = commands.add_parser("publish", help="publish a live session's arrangement as ROS 2 messages (CDR) on "
                                                  "the router, as vantage run --ros2 does")
    publish.add_argument("scenario", help="the session's scenario (the scene of the markers, the cameras' optics)")
    publish.add_argument("--agents", type=int, help="the session's override of the first camera entry's count")
    _bus_client(publish, session=False)
    publish.add_argument("--session", required=True, help="the session whose arrangement to publish")
    publish.add_argument("--timeout", type=_seconds, default=2.0, help="seconds to wait for the cameras' answers")
    publish.set_defaults(handler=cmd_publish)

    server = commands.add_parser("scene-server", help="answer visibility, focus and collision queries for a scene")
    server.add_argument("scenario")
    _bus_client(server)
    _overrides(server)
    _cache_flag(server)
    server.add_argument("--stay", action="store_true",
                        help="a living session: events will come; make the first one's revision as quick as the next")
    server.set_defaults(handler=cmd_scene_server)

    agent = commands.add_parser("agent", help="run one camera agent (the launcher starts them this way)")
    agent.add_argument("--scenario", required=True)
    agent.add_argument("--id", required=True, help="camera id, e.g. cam-2")
    agent.add_argument("--casebase", help="folder of case bases; this agent learns in <id>.sqlite there")
    agent.add_argument("--join", action="store_true", help="join a negotiation that is already running")
    agent.add_argument("--exit-when-final", action="store_true",
                       help="end once the negotiation has (default: linger, answering for its pose and following "
                            "the session, until vantage stop, SIGINT or SIGTERM)")
    _bus_client(agent)
    _overrides(agent)
    agent.set_defaults(handler=cmd_agent)

    template = commands.add_parser("agent-template", help="internal: what vantage run forks its agents from")
    template.add_argument("--socket-fd", type=int, required=True, help="the launcher's end of the requests")
    template.add_argument("preload", nargs="+", help="modules to import before the first fork")
    template.set_defaults(handler=cmd_agent_template)


def main(argv: list[str] | None = None) -> int:
    from launch.process import die_with_launcher

    die_with_launcher()
    try:
        args = parse_arguments(argv)
    except SystemExit as stop:  # --help, --version, or a refusal already said in one line
        return stop.code if isinstance(stop.code, int) else EXIT_INPUT
    from planning.errors import NoArrangement
    from protocol import logs
    from protocol.transport import ServiceError, exit_on_sigterm
    from scene.errors import InputError

    if args.log_level is not None:
        os.environ[logs.LOG_ENV] = args.log_level  # the children of a run inherit it
    logs.setup(args.log_level, service=args.command in SERVICES)
    if args.command in SERVICES and args.command != "agent-template":  # the template opens no Zenoh session
        logs.route_zenoh_logs(args.log_level)
    if args.command == "simulate":
        from launch.process import ONE_THREAD

        # every core's small products in one process: a BLAS thread pool made them 5x slower (plant_16)
        for name, value in ONE_THREAD.items():
            os.environ.setdefault(name, value)
    if getattr(args, "no_cache", False):
        os.environ["VANTAGE_NO_CACHE"] = "1"  # the children of a run inherit it
    if args.command in ("run", "bench", "sweep"):
        exit_on_sigterm(EXIT_TERMINATED)  # SIGTERM unwinds through the finally blocks that stop every child
    try:
        return args.handler(args)
    except InputError as error:
        print(f"vantage: error: {error.line()}", file=sys.stderr)
        return EXIT_INPUT
    except NoArrangement as error:
        print(f"vantage: error: {args.scenario}: cameras: {error}", file=sys.stderr)
        return EXIT_INPUT
    except ServiceError as error:
        print(f"vantage: error: {error}", file=sys.stderr)
        return EXIT_INFRA
    except BrokenPipeError:
        # whoever read stdout has gone (`vantage trace ... | head`, a launcher killed mid-run): nothing more
        # can be told, and the interpreter's own flush at exit must not fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except OSError as error:  # a disk that fills, a folder that goes away while the command writes
        where = f"{error.filename}: " if error.filename else ""
        print(f"vantage: error: {where}{error.strerror or error}", file=sys.stderr)
        return EXIT_INFRA
    except KeyboardInterrupt:
        print("vantage: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
