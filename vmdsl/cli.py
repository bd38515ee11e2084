"""The ``vmdsl`` command. Each subcommand parses its arguments and calls pipeline functions;
no pipeline logic lives here. Exit codes: :mod:`vmdsl.exitcodes` (one table, also in
docs/cli.md)."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from . import exitcodes
from .exitcodes import UserError

EXIT_OK, EXIT_INPUT, EXIT_USAGE, EXIT_INTERNAL = (
    exitcodes.OK, exitcodes.INPUT_ERROR, exitcodes.USAGE_ERROR, exitcodes.INTERNAL_ERROR)


class UsageError(UserError):
    """A command-line mistake (exit code ``usage_error``)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors: exit 2 with the usage line, never a traceback
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def _color(stream) -> bool:
    return stream.isatty() and os.environ.get("NO_COLOR") is None


def cmd_check(args) -> int:
    from .checker import check, control_rate, stiffness_warnings
    from .diagnostics import render_all
    from .overrides import resolve_params

    diagnostics = []
    for f in args.files:
        result = check(f, robot=args.robot)
        diagnostics += result.diagnostics
        if result.mechanism is not None and (args.params or args.set) and result.ok:
            values, extra = resolve_params(result.mechanism, args.params, args.set)
            diagnostics += extra
            if not any(d.severity == "error" for d in extra):  # W102 with these values, not the defaults
                diagnostics = [d for d in diagnostics if not (d.code == "W102" and d in result.diagnostics)]
                diagnostics += stiffness_warnings(result.mechanism, values, control_rate(result.mechanism))
    if not args.warnings:
        diagnostics = [d for d in diagnostics if d.severity == "error"]
    errors = sum(d.severity == "error" for d in diagnostics)
    warnings = len(diagnostics) - errors
    if args.format == "json":
        print(render_all(diagnostics, "json"))
    else:
        if diagnostics:
            print(render_all(diagnostics, "text", color=_color(sys.stdout)))
            print()
        files = len(args.files)
        status = "ok" if not errors else "failed"
        print(f"{status}: {files} file{'s' * (files != 1)} checked, {errors} error{'s' * (errors != 1)}, "
              f"{warnings} warning{'s' * (warnings != 1)}")
    return EXIT_INPUT if errors else EXIT_OK


def compile_or_report(args, checked=None, checked_for: str | None = None):
    """Compile the mechanism of a command, or print its diagnostics; None on failure. checked:
    the file's CheckResult from :func:`_check_only` for the robot ``checked_for`` (reused when
    it is what checking for ``args.robot`` gives)."""
    import vmdsl
    from .diagnostics import render_all

    robot = getattr(args, "robot", None)
    if checked is not None and not _same_robot(checked, checked_for, robot):
        checked = None
    try:
        return vmdsl.compile(args.file, robot=robot, params=getattr(args, "params", None),
                             overrides=getattr(args, "set", None) or None,
                             control_rate=getattr(args, "control_rate", None), checked=checked)
    except vmdsl.CompileError as exc:
        if exc.diagnostics:
            print(render_all(exc.diagnostics, "text", color=_color(sys.stderr)), file=sys.stderr)
        else:
            print(f"error: {exc}", file=sys.stderr)
        return None


def cmd_graph(args) -> int:
    from .graph import to_dot, to_text

    mech = compile_or_report(args)
    if mech is None:
        return EXIT_INPUT
    print(to_dot(mech.program) if args.format == "dot" else to_text(mech.program), end="")
    return EXIT_OK


def cmd_compile(args) -> int:
    """Write the compiled program (a .vmp, docs/program.md) that the C kernel runs on its own."""
    from .outputs import OutputError

    mech = compile_or_report(args)
    if mech is None:
        return EXIT_INPUT
    for warning in mech.warnings:  # W103: the first tick beyond the robot's limits at its start pose
        print(warning.render(color=_color(sys.stderr)), file=sys.stderr)
    out = Path(args.output) if args.output else Path(Path(args.file).stem + ".vmp")
    try:
        mech.save(out)
    except OSError as exc:
        raise OutputError(f"cannot write {out}: {exc.strerror or exc}") from None
    p = mech.program
    robot = f"{mech.profile.name} ({p.nq} joints, {len(p.hosts)} host joints)" if mech.profile else "no robot"
    print(f"wrote {out} ({len(mech.image)} bytes): {robot}, {len(p.nodes)} nodes, {len(p.laws)} laws, "
          f"{p.nv} virtual DoFs, {len(p.switches)} switch rules, {len(p.instrs)} parameter instructions, "
          f"{1.0 / mech.control_period:g} Hz")
    return EXIT_OK


DURATION_EXPECTED = "{!r} is not a duration: a finite time > 0 s, e.g. 20s, 500ms, 2min"


def _number_with_unit(text: str, default_dim) -> tuple[float, object, bool]:
    """'500 ms' -> (0.5, TIME, True): the value in SI units, its dimension (``default_dim``
    without a unit) and whether a unit was written. Raises ValueError."""
    from .units import UnitError, parse_unit

    t = text.strip()
    num = t.rstrip("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ ")
    unit = t[len(num):].strip()
    try:
        value = float(num)
        factor, dim = parse_unit(unit) if unit else (1.0, default_dim)
    except UnitError as exc:
        raise ValueError(str(exc)) from None
    return value * factor, dim, bool(unit)


def parse_duration(text: str) -> float:
    """'20s', '500 ms', '2 min' or a plain number of seconds -> [s]."""
    from .units import TIME

    try:
        seconds, dim, _ = _number_with_unit(text, TIME)
    except ValueError:
        raise argparse.ArgumentTypeError(DURATION_EXPECTED.format(text)) from None
    if dim != TIME or not 0 < seconds < math.inf:
        raise argparse.ArgumentTypeError(DURATION_EXPECTED.format(text))
    return seconds


def finite_number(positive: bool, expected: str):
    """An argparse type: a finite number > 0 (positive) or >= 0; ``expected`` ends the message
    ``'x' is not ...``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not ((0 < value) if positive else (0 <= value)) or not value < math.inf:
            raise argparse.ArgumentTypeError(f"{text!r} is not {expected}")
        return value

    return parse


#: An energy bound [J].
parse_energy = finite_number(False, "an energy bound: a finite number of joules >= 0, e.g. --max-energy 50")
#: A control rate [Hz].
parse_rate = finite_number(True, "a control rate: a finite number of Hz > 0, e.g. 1000")


def parse_seed(text: str) -> int:
    """A seed of the sensor noise: a whole number in vmdsl.simulate.SEED_RANGE."""
    from .simulate import SEED_RANGE

    lo, hi = SEED_RANGE
    try:
        seed = int(text)
    except ValueError:
        seed = None
    if seed is None or not lo <= seed <= hi:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a seed: a whole number in {lo} .. {hi} (2**32 - 1), e.g. --seed 1")
    return seed


def bounded_duration(low: float, high: float):
    """An argparse type: a duration (as :func:`parse_duration`) in [low, high] [s]."""

    def parse(text: str) -> float:
        value = parse_duration(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text!r} is outside {low:g} s .. {high:g} s")
        return value

    return parse


def cmd_simulate(args) -> int:
    from .simulate import Progress

    with Progress(args.duration, sys.stderr) as bar, bar.above():  # on a terminal: what it does, from the start
        bar.stage(f"checking {args.file}")
        return _simulate(args, bar)


def _simulate(args, bar) -> int:
    from .robots import ProfileError, bare_urdf_note, load_profile
    from .sim.scene import SceneError
    from .simulate import simulate, summary_table
    from .stopsignals import StopRequests

    scene = None
    checked_for = args.robot
    result = _check_only(args)
    if result is None:
        return EXIT_INPUT
    checked = result.mechanism
    robot = args.robot
    if checked.robot is not None:
        from .sim.scene import default_scene, load_scene

        args.scene = args.scene or default_scene(checked, robot or checked.robot.target)
        bar.stage(f"loading the scene {args.scene}")
        # the robot is the mechanism's (its `robot` statement, or --robot): the scene is built
        # for it; a scene robot given with --scene-set must be the same one
        overrides = _scene_overrides(args.scene_set)
        wanted = robot or checked.robot.target
        chosen = overrides.setdefault("robot", wanted)
        try:
            scene = load_scene(args.scene, overrides=overrides, origin="--scene-set")
            mech_profile = load_profile(wanted)
        except (SceneError, ProfileError) as exc:
            print(f"vmdsl simulate: error: {exc}", file=sys.stderr)
            return EXIT_INPUT
        note = bare_urdf_note(mech_profile)
        if note:
            print(f"vmdsl simulate: note: {note}", file=sys.stderr)
        if scene.profile.source != mech_profile.source or scene.profile.name != mech_profile.name:
            print(f"vmdsl simulate: error: --scene-set robot={chosen} builds the scene for "
                  f"{scene.profile.name!r}, but the mechanism is compiled for {mech_profile.name!r}; "
                  f"hint: --robot {chosen} compiles the file for the scene's robot", file=sys.stderr)
            return EXIT_INPUT
        robot = robot or wanted  # (a bare URDF: its path, not its stem)
        if not _provide(args, scene, checked):
            return EXIT_INPUT
    args.robot = robot
    bar.stage(f"compiling {args.file}" + (f" for {robot}" if robot else ""))
    mech = compile_or_report(args, result, checked_for)
    if mech is None:
        return EXIT_INPUT
    out = Path(args.out) if args.out else Path("runs") / Path(args.file).stem
    meta = {"mechanism": args.file, "params": args.params, "set": args.set, "argv": sys.argv[1:]}
    import gc

    gc.freeze()  # what the set-up made (modules, models) stays out of every later full collection
    try:
        with StopRequests(sys.stderr) as stop:  # Ctrl-C and SIGTERM stop the run, which saves what it has
            result = simulate(mech, scene, args.duration, seed=args.seed, out_dir=out, record=args.record,
                              live=args.live, cut_mode=args.cut_mode, progress=bar, meta=meta,
                              force=args.force, stop=stop, log_level=args.log_level, loop=args.loop)
            bar.stage("summarizing")
            text = summary_table(result, mech, cycles=args.cycles)
    except SceneError as exc:
        print(f"vmdsl simulate: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    bar.close()
    print(text)
    if result.write_errors:
        from .outputs import OutputError

        print(OutputError.for_files(result.write_errors).render("vmdsl simulate"), file=sys.stderr)
    return result.exit_code


def _provide(args, scene, checked) -> bool:
    """Put the values ``scene`` provides (its ``[provides]``) before the user's ``--set``; False
    after reporting a clash."""
    from .sim.provides import scene_parameters

    provided, clashes = scene_parameters(scene, checked.params, args.set)
    if clashes:
        from .diagnostics import render_all

        print(render_all(clashes, color=_color(sys.stderr)), file=sys.stderr)
        return False
    args.set = provided + list(args.set)
    return True


def cmd_run(args) -> int:
    """Drive a Franka arm (or a franky-sim server, or the backend --backend names) with a compiled mechanism."""
    mech = compile_or_report(args)
    if mech is None:
        return EXIT_INPUT
    if mech.profile is None:
        print("vmdsl run: error: this mechanism has no robot ('robot arm = fr3')", file=sys.stderr)
        return EXIT_INPUT
    from .hardware.registry import backend_name

    franka = backend_name(mech.profile, args.backend) == "franka"  # a UserError when none is named
    if franka and not args.robot_ip and not args.sim:
        raise UsageError("give --robot-ip ADDR (a robot or a running franky-sim), or --sim to start franky-sim here")
    scene = None
    if not franka:  # a simulated plant: its scene provides parameters, as for vmdsl simulate
        from .sim.scene import SceneError, default_scene, load_scene

        robot = str(mech.profile.source or mech.profile.urdf_path)  # (a bare URDF: its path)
        try:
            scene = load_scene(args.scene or default_scene(mech.mech, robot), {"robot": robot})
        except SceneError as exc:
            print(f"vmdsl run: error: {exc}", file=sys.stderr)
            return EXIT_INPUT
        given = list(args.set)
        if not _provide(args, scene, mech.mech):
            return EXIT_INPUT
        if args.set != given:  # compiled again with the scene's values
            mech = compile_or_report(args)
            if mech is None:
                return EXIT_INPUT
    from .hardware.session import run_on_robot

    q0 = None
    if args.scene and franka:
        if not args.sim:
            raise UsageError("--scene picks franky-sim's start pose; it needs --sim")
        from .sim.scene import SceneError, load_scene
        from .sim.startpose import start_pose

        try:
            q0 = start_pose(load_scene(args.scene, {"robot": str(mech.profile.source or mech.profile.name)}))
        except SceneError as exc:
            print(f"vmdsl run: error: {exc}", file=sys.stderr)
            return EXIT_INPUT
    out = Path(args.out) if args.out else Path("runs") / f"{Path(args.file).stem}-robot"
    meta = {"mechanism": args.file, "params": args.params, "set": args.set, "argv": sys.argv[1:]}
    result = run_on_robot(mech, args.robot_ip, args.duration, out, sim=args.sim, realtime=args.realtime,
                          energy_bound=args.max_energy, record=args.record, out=sys.stderr, meta=meta, q0=q0,
                          force=args.force, connect_timeout=args.connect_timeout, state_timeout=args.state_timeout,
                          backend=args.backend, scene=scene)
    if (out / "metrics.json").is_file():  # the run's summary, as vmdsl summary prints it
        from .summary import Run, report

        print(report(Run.load(out)))
    return result.exit_code


def cmd_replay(args) -> int:
    import signal

    from .record.replay import NoDisplayError, ReplayError, replay, screenshot

    def stop(signum, frame):  # SIGTERM too: never leave the viewer running without us
        raise KeyboardInterrupt

    try:
        if args.screenshot:
            w, h = (int(v) for v in args.window_size.lower().split("x"))
            print(screenshot(args.recording, args.screenshot, (w, h)))
            return EXIT_OK
        signal.signal(signal.SIGTERM, stop)  # before the viewer starts: a SIGTERM once its URL is out must not orphan it
        url, viewer = replay(args.recording, web=args.web, port=args.port, bind=args.bind)
    except NoDisplayError as exc:
        raise UserError(str(exc), exc.hint, outcome="no_display") from None
    except ReplayError as exc:
        print(f"vmdsl replay: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except ValueError:
        raise UsageError(f"--window-size needs WxH, got {args.window_size!r}") from None
    except KeyboardInterrupt:  # stopped while the viewer started (replay() stopped it)
        return EXIT_OK
    try:
        if url:
            print("serving until Ctrl-C", flush=True)
        return viewer.wait()
    except KeyboardInterrupt:
        return EXIT_OK
    finally:
        viewer.stop()


def cmd_summary(args) -> int:
    """The summary of a run folder: outcome, metrics, trends over the cycles, result line."""
    from .summary import Run, report

    print(report(Run.load(args.run), cycles=args.cycles))
    return EXIT_OK


def _add_summary_parser(sub) -> None:
    p = sub.add_parser("summary", help="the summary of a run folder: metrics, trends over cycles, warnings")
    p.add_argument("run", metavar="RUN_DIR", help="a folder written by vmdsl simulate or vmdsl run")
    p.add_argument("--cycles", action="store_true", help="print every cycle (period, forces, work)")
    p.set_defaults(func=cmd_summary)


def cmd_plot(args) -> int:
    """The figures of a run folder: matplotlib files, and their numbers as CSV (--csv)."""
    from .plot import KINDS, data, figure, save
    from .summary import Run

    run = Run.load(args.run)
    kinds = list(KINDS) if args.what == "all" else [args.what]
    if len(kinds) > 1 and args.csv:
        raise UsageError("--csv takes one figure's numbers: give --what KIND with it")
    for kind in kinds:
        out = _figure_path(args.output, run.name, kind, several=len(kinds) > 1)
        print(save(figure(run, kind), out))
        if args.csv:
            print(data(run, kind).write_csv(args.csv))
    return EXIT_OK


def _figure_path(output: str | None, name: str, kind: str, several: bool) -> Path:
    """-o FILE, or with several figures -o FOLDER; by default NAME-KIND.png here."""
    default = f"{name}-{kind}.png"
    if output is None:
        return Path(default)
    out = Path(output)
    if several:
        if out.suffix:
            raise UsageError(f"--what all writes one file per figure: -o takes a folder, got {output!r}")
        out.mkdir(parents=True, exist_ok=True)
        return out / default
    return out


PLOT_KINDS = "cycles|phase|energy|return-map|all"  # vmdsl.plot.KINDS (a test checks), without importing it


def _add_plot_parser(sub) -> None:
    p = sub.add_parser("plot", help="the paper's figures from a run folder (matplotlib)")
    p.add_argument("run", metavar="RUN_DIR", help="a folder written by vmdsl simulate or vmdsl run")
    p.add_argument("--what", default="cycles", metavar=PLOT_KINDS,
                   help="which figure (default cycles; all: each, into the folder -o)")
    p.add_argument("-o", "--output", metavar="FILE", help="FILE.png, .svg or .pdf (default RUN-WHAT.png here)")
    p.add_argument("--csv", metavar="FILE", help="also write the figure's numbers as CSV")
    p.set_defaults(func=cmd_plot)


def cmd_compare(args) -> int:
    """Runs side by side: set-up differences, metrics and their differences, one figure."""
    from .compare import compare, compare_figure
    from .plot import save

    table = compare(args.runs)
    print(table.text())
    if args.csv:
        print(f"table: {table.write_csv(args.csv)}")
    if args.output:
        print(f"figure: {save(compare_figure(table.runs), args.output)}")
    return EXIT_OK


def _add_compare_parser(sub) -> None:
    p = sub.add_parser("compare", help="runs side by side: metrics, differences, one overlaid figure")
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="two or more run folders (the first is the reference)")
    p.add_argument("-o", "--output", metavar="FILE", help="the overlaid figure: FILE.png, .svg or .pdf")
    p.add_argument("--csv", metavar="FILE", help="also write the table as CSV")
    p.set_defaults(func=cmd_compare)


def cmd_robustness(args) -> int:
    """The robustness table: controllers x knives x board heights x seeds (vmdsl.robustness)."""
    from .robustness import (Settings, check_controllers, default_controllers, heights_mm, limits,
                             parse_controller, run_table)

    controllers = tuple(parse_controller(c) for c in args.controller) or default_controllers()
    check_controllers(controllers)
    if args.ray is not None and args.workers != 1:
        raise UsageError("give --workers N (local processes) or --ray ADDRESS, not both")
    knives = [k.strip() for k in args.knives.split(",") if k.strip()]
    settings = Settings(controllers, args.scene, args.duration, list(args.scene_set))
    rows = run_table(settings, knives, heights_mm(args.heights), args.seeds, Path(args.out), extend=args.extend,
                     max_height=args.max_height / 1e3, workers=args.workers, ray_address=args.ray, stream=sys.stderr)
    out = Path(args.out)
    print(f"{len(rows)} runs ({sum(bool(r['success']) for r in rows)} succeeded): {out / 'robustness.md'}, "
          f"robustness.csv, robustness.png")
    found = limits(rows)
    for c, k in ((c.name, k) for c in controllers for k in knives):
        e = found[(c, k)]
        below = "never" if e["first_below_100"] is None else f"{e['first_below_100']:g} mm"
        print(f"  {c} {k}: below 100% from {below} (highest run {e['highest']:g} mm)")
    return EXIT_OK


def _add_robustness_parser(sub) -> None:
    p = sub.add_parser("robustness", help="the robustness table: success rate per controller, knife and board height")
    p.add_argument("--controller", action="append", default=[], metavar="NAME=FILE[:PARAMS]",
                   help="a mechanism under test (repeatable; default the paper's four: vmc, impedance_high, "
                        "impedance_low, hybrid from mechanisms/ here)")
    p.add_argument("--knives", default="knife1,knife2", help="knives, comma-separated (default knife1,knife2)")
    p.add_argument("--heights", default="0:40:4", metavar="FIRST:LAST:STEP|H1,H2",
                   help="extra board heights [mm] (default 0:40:4)")
    p.add_argument("--seeds", type=parse_workers, default=5, metavar="N",
                   help="runs per cell: sensor noise and start-pose perturbation seeds 0..N-1 (default 5)")
    p.add_argument("--duration", type=parse_duration, default=10.0, help="simulated time per run (default 10 s)")
    p.add_argument("--extend", action="store_true",
                   help="add heights in the grid's step while a controller still succeeds at its highest board")
    p.add_argument("--max-height", type=float, default=80.0, metavar="MM", help="the highest board --extend runs (default 80)")
    _add_scene_args(p)
    p.add_argument("--workers", type=parse_workers, default=1, metavar="N", help="local worker processes (default 1)")
    p.add_argument("--ray", metavar="ADDRESS|auto|local", help="run on a Ray cluster (local: start one here)")
    p.add_argument("--out", required=True, help="the table's folder; runs kept there are skipped on a rerun")
    p.set_defaults(func=cmd_robustness)


def cmd_trajectory(args) -> int:
    """A run folder's end-effector pose over time as a samples file (vmdsl.trajectory)."""
    from .outputs import OutputError
    from .trajectory import run_trajectory, write_trajectory

    traj = run_trajectory(args.run, frame=args.frame, step=args.step, cycles=args.cycles)
    try:
        out = write_trajectory(traj, args.output)
    except OSError as exc:
        raise OutputError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    print(f"wrote {out}: {len(traj.t)} samples of {traj.frame} over {traj.t[-1]:.3f} s "
          f"({int(traj.cut.sum())} in the cutting mode)")
    return EXIT_OK


def parse_cuts(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of cuts: a whole number of 1 or more")
    return value


def _add_trajectory_parser(sub) -> None:
    p = sub.add_parser("trajectory", help="a run's end-effector pose over time as a samples file (.csv)")
    p.add_argument("run", metavar="RUN_DIR", help="a folder written by vmdsl simulate or vmdsl run")
    p.add_argument("-o", "--output", required=True, metavar="FILE.csv", help="the samples file to write")
    p.add_argument("--frame", default="knife_mount", help="the robot frame whose pose is exported (default knife_mount)")
    p.add_argument("--step", type=parse_duration, default=0.01, help="interval between samples (default 10ms)")
    p.add_argument("--cycles", type=parse_cuts, metavar="N", help="only up to the end of the run's N-th cut")
    p.set_defaults(func=cmd_trajectory)


def _load_for(args, command: str):
    """(mechanism, scene) of a command as ``vmdsl simulate`` loads them (the scene's provided
    values before ``--set``; the scene built for the mechanism's robot, by default the one
    ``vmdsl simulate`` picks), or None after printing why not."""
    from .sim.scene import SceneError, default_scene, load_scene

    checked_for = args.robot
    result = _check_only(args)
    if result is None:
        return None
    scene = None
    if result.mechanism.robot is not None:
        wanted = args.robot or result.mechanism.robot.target
        overrides = _scene_overrides(args.scene_set)
        overrides.setdefault("robot", wanted)
        try:
            scene = load_scene(args.scene or default_scene(result.mechanism, wanted), overrides=overrides,
                               origin="--scene-set")
        except SceneError as exc:
            print(f"vmdsl {command}: error: {exc}", file=sys.stderr)
            return None
        args.robot = args.robot or wanted
        if not _provide(args, scene, result.mechanism):
            return None
    mech = compile_or_report(args, result, checked_for)
    return None if mech is None else (mech, scene)


def cmd_poincare(args) -> int:
    """The stability certificate: eigenvalues of the linearised Poincare map (vmdsl.poincare)."""
    import json

    from .outputs import write_text
    from .poincare import NoCrossing, certify, report
    from .runlog import to_json

    loaded = _load_for(args, "poincare")
    if loaded is None:
        return EXIT_INPUT
    mech, scene = loaded
    qbar = None if args.qbar == "auto" else _qbar(args.qbar)
    say = (lambda text: print(text, file=sys.stderr, flush=True)) if sys.stderr.isatty() else None
    try:
        cert = certify(mech, scene, joint=args.joint, qbar=qbar, eps=args.eps[0], eps_unit=args.eps[1],
                       perturb=args.perturb, settle=args.settle, check=not args.no_check, seed=args.seed,
                       central=args.central, progress=say)
    except NoCrossing as exc:
        raise UserError(f"no periodic motion to certify: {exc}",
                        "check that the mechanism cycles (vmdsl simulate), or choose another --joint/--qbar",
                        outcome="no_cycles") from None
    out = Path(args.out) if args.out else Path("runs") / f"{Path(args.file).stem}-poincare"
    data = dict(cert.to_dict(), mechanism=args.file, params=args.params, set=args.set,
                scene=getattr(scene, "name", None), scene_set=args.scene_set, argv=sys.argv[1:])
    try:
        out.mkdir(parents=True, exist_ok=True)
        path = write_text(out / "poincare.json", json.dumps(data, indent=1, default=to_json) + "\n")
        from .outputs import atomic_file
        from .poincare import certificate_figure

        with atomic_file(out / "poincare.png") as tmp:
            certificate_figure(cert).savefig(tmp, format="png", dpi=110)
    except OSError as exc:
        from .outputs import OutputError

        raise OutputError(f"cannot write in {out}: {exc.strerror or exc}") from None
    print(report(cert))
    print(f"wrote {path}, {out / 'poincare.png'}")
    return EXIT_OK


def _qbar(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise UsageError(f"--qbar {text!r} is not 'auto' or a finite number (rad for a joint, m for a virtual DoF)")
    return value


EPS_EXPECTED = "a perturbation: a finite number > 0 (e.g. 0.01) or a length of knife-tip motion (e.g. 1mm)"


def parse_eps(text: str) -> tuple[float, str]:
    """'0.01' -> (0.01, 'rad'): in the state's own units; '1mm' -> (0.001, 'm'): knife-tip motion."""
    from .units import LENGTH

    try:
        value, dim, has_unit = _number_with_unit(text, None)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {EPS_EXPECTED}") from None
    if (has_unit and dim != LENGTH) or not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"{text!r} is not {EPS_EXPECTED}")
    return value, ("m" if has_unit else "rad")


def _add_poincare_parser(sub) -> None:
    p = sub.add_parser("poincare", help="the stability certificate: eigenvalues of the linearised Poincare map")
    _add_mechanism_args(p)
    _add_scene_args(p, default=None)
    p.add_argument("--joint", type=int, default=1, metavar="J",
                   help="section coordinate: 1-based, the robot's joints then the virtual DoFs (default 1)")
    p.add_argument("--qbar", default="auto", metavar="auto|VALUE",
                   help="section value [rad or m] (default auto: the middle of the coordinate's range)")
    p.add_argument("--eps", type=parse_eps, default=(0.01, "rad"),
                   help="perturbation along each direction: a number in the state's units (default 0.01, "
                        "the paper's) or a length of knife-tip motion, e.g. 1mm")
    p.add_argument("--perturb", choices=("contact", "all"), default="contact",
                   help="contact: the tangent directions that keep the blade on the board (default); "
                        "all: the paper's unit vectors of every tangent coordinate")
    p.add_argument("--settle", type=parse_duration, default=10.0, help="free run before the crossings (default 10 s)")
    p.add_argument("--no-check", action="store_true", help="skip the eps/3 and 3 eps robustness check")
    p.add_argument("--central", action="store_true",
                   help="central differences (twice the runs) instead of the paper's forward ones")
    p.add_argument("--seed", type=parse_seed, default=0, help="seed of the sensor noise (0 .. 2**32 - 1)")
    p.add_argument("--control-rate", type=parse_rate, metavar="HZ",
                   help="without a robot: ticks per second of the virtual masses (default 1000)")
    p.add_argument("--out", help="output folder for poincare.json (default runs/<mechanism name>-poincare)")
    p.set_defaults(func=cmd_poincare)


def cmd_sweep(args) -> int:
    """One simulation (and certificate) per parameter variation (vmdsl.sweep)."""
    from .sweep import Settings, compare, run_sweep, variations

    result = _check_only(args)
    if result is None:
        return EXIT_INPUT
    checked = result.mechanism
    settings = Settings(args.file, args.params, list(args.set), args.scene, list(args.scene_set),
                        args.duration, args.seeds, args.poincare, args.robot)
    vary = [v for item in args.vary for v in _split_vary(item)]
    rows = variations(checked, settings, vary, args.by)
    if args.ray is not None and args.workers != 1:
        raise UsageError("give --workers N (local processes) or --ray ADDRESS, not both")
    table = run_sweep(settings, rows, Path(args.out), workers=args.workers, ray_address=args.ray, stream=sys.stderr)
    failed = sum(bool(r["reason"]) for r in table)
    print(f"{len(table)} rows ({failed} failed): {Path(args.out) / 'sweep.md'}, sweep.csv, sweep.parquet, sweep.png")
    if args.compare:
        print(compare(table))
    return EXIT_OK


def _split_vary(item: str) -> list[str]:
    """'k1,k2' -> ['k1', 'k2']; a listed-values item (k1=10|20) stays whole."""
    return [item] if "=" in item else [v.strip() for v in item.split(",") if v.strip()]


def parse_share(text: str) -> float:
    """'20%' or '0.2' -> 0.2 (a share in (0, 1))."""
    t = text.strip()
    try:
        value = float(t[:-1]) / 100.0 if t.endswith("%") else float(t)
    except ValueError:
        value = math.nan
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a variation: a share in (0, 1) or a percentage, e.g. 20%")
    return value


def parse_workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= 256:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of worker processes: 1 .. 256")
    return value


def _add_sweep_parser(sub) -> None:
    p = sub.add_parser("sweep", help="one simulation (and certificate) per parameter variation: the sensitivity table")
    _add_mechanism_args(p)
    _add_scene_args(p)
    p.add_argument("--vary", action="append", required=True, metavar="K1,K2|K=V1|V2",
                   help="parameters to vary by --by (k1,k2), listed values (k1=20N/m|40N/m) or scene values "
                        "(scene.board.height_offset=0.02|0.04); repeatable")
    p.add_argument("--by", type=parse_share, default=0.2, help="the variation of each parameter (default 20%%)")
    p.add_argument("--duration", type=parse_duration, default=20.0, help="simulated time per row (default 20 s)")
    p.add_argument("--poincare", action="store_true", help="also the stability certificate (max|lambda|) per row")
    p.add_argument("--seeds", type=parse_workers, default=1, metavar="N", help="sensor-noise seeds per row (mean)")
    p.add_argument("--workers", type=parse_workers, default=1, metavar="N", help="local worker processes (default 1)")
    p.add_argument("--ray", metavar="ADDRESS|auto|local", help="run the rows on a Ray cluster (local: start one here)")
    p.add_argument("--compare", action="store_true", help="print our rows beside the paper's Table 5b")
    p.add_argument("--out", required=True, help="the sweep's folder; rows kept there are skipped on a rerun")
    p.set_defaults(func=cmd_sweep)


def _add_scene_args(p, default: str | None = "rock_chop") -> None:
    p.add_argument("--scene", default=default, help="scene name in robots/scenes/ or a .toml path" + (
        "" if default else " (default: the one vmdsl simulate picks for the file's robot)"))
    p.add_argument("--scene-set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene value, e.g. --scene-set board.height_offset=0.04 or knife=knife2")


def _check_only(args):
    """The CheckResult of the command's file for ``args.robot``, or None after printing its
    errors."""
    from .checker import check
    from .diagnostics import render_all

    result = check(args.file, robot=args.robot)
    if not result.ok:
        print(render_all([d for d in result.diagnostics if d.severity == "error"], color=_color(sys.stderr)),
              file=sys.stderr)
        return None
    return result


def _same_robot(checked, before: str | None, robot: str | None) -> bool:
    """Whether the file ``checked`` for the robot ``before`` is what checking it for ``robot``
    gives: the same override, or none and the robot the file names."""
    named = checked.mechanism.robot.target if checked.mechanism.robot is not None else None
    return robot == before or (before is None and robot == named)


def _scene_overrides(items: list[str]) -> dict:
    import ast

    out = {}
    for item in items:
        if "=" not in item:
            raise UsageError(f"--scene-set needs KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        text = value.strip()
        try:
            out[key.strip()] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            try:  # nan, inf: a number the schema then rejects as not finite
                out[key.strip()] = float(text)
            except ValueError:
                out[key.strip()] = text
    return out


def _add_mechanism_args(p) -> None:
    p.add_argument("file", metavar="FILE", help="a .vm mechanism")
    p.add_argument("--robot", help="another robot profile than the file's (e.g. panda)")
    p.add_argument("--params", help="a named parameter set of the file")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter, e.g. --set k2=150N/m (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vmdsl", description="Virtual-model controllers from .vm files.")
    parser.add_argument("--version", action="version", version=f"vmdsl {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("check", help="check .vm files and report every problem")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--format", choices=("text", "json"), default="text")
    p.add_argument("--robot", help="check against another robot profile (e.g. panda)")
    p.add_argument("--params", help="also check a named parameter set")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="also check a parameter override, e.g. --set k2=150N/m")
    p.add_argument("--no-warnings", dest="warnings", action="store_false", help="report errors only")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("graph", help="show the evaluation graph of a compiled mechanism")
    _add_mechanism_args(p)
    p.add_argument("--format", choices=("text", "dot"), default="text")
    p.set_defaults(func=cmd_graph)

    p = sub.add_parser("compile", help="write the compiled program (.vmp) a C/C++ host runs with vmdsl/kernel")
    _add_mechanism_args(p)
    p.add_argument("-o", "--output", metavar="PROG.vmp", help="the program file (default: FILE's name with .vmp)")
    p.add_argument("--control-rate", type=parse_rate, metavar="HZ",
                   help="ticks per second the host runs it at (default: the robot profile's, else 1000)")
    p.set_defaults(func=cmd_compile)

    p = sub.add_parser("simulate", help="simulate a mechanism in MuJoCo and compute the cutting metrics")
    _add_mechanism_args(p)
    p.add_argument("--scene", default=None,
                   help="scene name in robots/scenes/ or a .toml path (default: rock_chop for a mechanism that "
                        "uses the knife_mount frame, rock_chop_ROBOT where one is bundled; else empty)")
    p.add_argument("--scene-set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene value, e.g. --scene-set board.height_offset=0.04 or knife=knife2")
    p.add_argument("--duration", type=parse_duration, default=20.0, help="simulated time, e.g. 20s (default 20 s)")
    p.add_argument("--out", help="output folder (default runs/<mechanism name>); must be new or empty")
    p.add_argument("--force", action="store_true", help="replace an earlier run in the output folder")
    p.add_argument("--seed", type=parse_seed, default=0, help="seed of the sensor noise (0 .. 2**32 - 1)")
    p.add_argument("--live", nargs="?", const="spawn", default=None, metavar="URL",
                   help="stream to a rerun viewer while running: spawn one, or connect to URL")
    p.add_argument("--no-record", dest="record", action="store_false", help="do not write a rerun recording")
    p.add_argument("--log", dest="log_level", choices=("default", "elements", "full"), default="default",
                   help="what timeseries.parquet holds: default (state float64, geometry float32), elements "
                        "(also element details), full (every column in float64); docs/cli.md")
    p.add_argument("--cut-mode", help="the mode that is the cutting phase (default: 'cut')")
    p.add_argument("--cycles", action="store_true", help="print every cycle (period, forces, work)")
    p.add_argument("--loop", choices=("auto", "c", "python"), default="auto",
                   help="what ticks a run with a robot: auto (the C loop where it covers the run: no food, no "
                        "--live; else python), c, or python (the run loop of `vmdsl run`, each tick timed)")
    p.set_defaults(func=cmd_simulate)

    _add_summary_parser(sub)
    _add_plot_parser(sub)
    _add_compare_parser(sub)
    _add_poincare_parser(sub)
    _add_sweep_parser(sub)
    _add_trajectory_parser(sub)
    _add_robustness_parser(sub)

    p = sub.add_parser("run", help="drive a Franka arm (libfranka protocol) with a mechanism at 1 kHz")
    _add_mechanism_args(p)
    p.add_argument("--robot-ip", help="address of the robot (or of a franky-sim server)")
    p.add_argument("--sim", action="store_true", help="start a franky-sim server on loopback and run on it")
    p.add_argument("--scene", help="with --sim: start franky-sim at this scene's automatic start pose; "
                                   "with --backend mujoco: the scene whose plant is driven")
    p.add_argument("--backend", help="what drives the robot (default: the robot profile's, franka for the FR3): "
                                     "a name (franka, mujoco: the scene's MuJoCo plant through the same loop) "
                                     "or a module path")
    p.add_argument("--duration", type=parse_duration, default=10.0, help="run time, e.g. 10s (default 10 s)")
    p.add_argument("--out", help="output folder (default runs/<mechanism name>-robot); must be new or empty")
    p.add_argument("--force", action="store_true", help="replace an earlier run in the output folder")
    p.add_argument("--max-energy", type=parse_energy, default=50.0, metavar="J",
                   help="refuse to start above this stored energy [J] (default 50)")
    p.add_argument("--realtime", choices=("enforce", "ignore"), default="enforce",
                   help="libfranka's real-time kernel check (ignore for franky-sim)")
    p.add_argument("--connect-timeout", type=bounded_duration(0.001, 600), default=None, metavar="DURATION",
                   help="give up connecting after this long (default 10s)")
    p.add_argument("--state-timeout", type=bounded_duration(0.002, 10), default=None, metavar="DURATION",
                   help="stop when no robot state arrives for this long (default 20ms for a robot, "
                        "900ms on a loopback address: franky-sim)")
    p.add_argument("--no-record", dest="record", action="store_false", help="do not write a rerun recording")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("replay", help="open a recording (.rrd) in the rerun viewer")
    p.add_argument("recording", metavar="FILE", help="a .rrd written by vmdsl simulate or vmdsl run")
    p.add_argument("--web", action="store_true", help="serve the web viewer on localhost and print its address")
    p.add_argument("--port", type=int, default=9090, help="web viewer port (default 9090)")
    p.add_argument("--bind", default="127.0.0.1", help="web viewer address (default 127.0.0.1)")
    p.add_argument("--screenshot", metavar="PNG", help="render the recording headless into PNG and exit")
    p.add_argument("--window-size", default="1400x800", help="screenshot size WxH")
    p.set_defaults(func=cmd_replay)
    return parser


def _version() -> str:
    from . import __version__

    return __version__


def main(argv: list[str] | None = None) -> int:
    # vmdsl never renders with MuJoCo: without this, `import mujoco` loads its OpenGL context
    # and glfw (~60 ms); a user's own MUJOCO_GL wins
    os.environ.setdefault("MUJOCO_GL", "disable")
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return args.func(args)
    except UserError as exc:  # a user mistake or an unusable output folder: its own exit code
        print(exc.render(f"vmdsl {args.command}"), file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return exitcodes.INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:  # a bug in vmdsl: say so in one line, no traceback for users
        if os.environ.get("VMDSL_DEBUG"):
            raise
        print(f"vmdsl: internal error ({type(exc).__name__}: {exc}); this is a bug in vmdsl. "
              f"Run again with VMDSL_DEBUG=1 for the traceback and please report it.", file=sys.stderr)
        return EXIT_INTERNAL


#: Commands that leave nothing behind them once main() returns (files written, flushed and
#: closed; no server, viewer or cluster to shut down): :func:`run` ends their process at once.
QUICK_EXIT = ("check", "simulate")


def run() -> None:
    """The ``vmdsl`` command (and ``python -m vmdsl``): :func:`main`, then the process's exit.
    After a command of :data:`QUICK_EXIT` (simulate without ``--live``) the interpreter's
    teardown is skipped (``os._exit`` once stdout and stderr are flushed): ~0.2 s, mostly
    rerun's shutdown of recording streams the command has already flushed and closed."""
    argv = sys.argv[1:]
    code = main(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    if command in QUICK_EXIT and "--live" not in argv:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more to say
            pass
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
