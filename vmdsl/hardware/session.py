"""`vmdsl run`: a compiled mechanism on a Franka arm (or a franky-sim server), recorded.

The mechanism object is the same one `vmdsl simulate` uses; only the backend differs.
"""

from __future__ import annotations

import sys
from contextlib import ExitStack
from pathlib import Path
from typing import TextIO

from vmdsl.hardware.loop import MechanismController, RunResult, run
from vmdsl.hardware.registry import Target, backend_opener, open_backend

DEFAULT_ENERGY_BOUND = 50.0  # [J] refuse to start above this stored energy
CONTROL_RATE = 1000.0  # [Hz] of a Franka arm


def loop_log_width(mech) -> int:
    """Values per tick the loop logs at most: t, q, dq, tau, wrench, tau_ext, the torque
    request, four timings and the energy (see ``_Runner._prepare``), plus the mechanism's and
    its energy split (:func:`vmdsl.sim.energy.split_groups`)."""
    from vmdsl.sim.energy import split_groups

    return 5 * mech.profile.nq + 12 + sum(mech.log_groups().values()) + sum(split_groups(True).values())


def run_on_robot(mech, robot_ip: str | None, duration: float, out_dir: Path, *, sim: bool = False,
                 realtime: str = "enforce", energy_bound: float = DEFAULT_ENERGY_BOUND,
                 record: bool = True, out: TextIO | None = sys.stderr, meta: dict | None = None,
                 q0=None, force: bool = False, connect_timeout: float | None = None,
                 state_timeout: float | None = None, backend: str | None = None, scene=None,
                 seed: int = 0, analyses: tuple[str, ...] = ("poincare",)) -> RunResult:
    """Run ``mech`` for ``duration`` [s] on the robot at ``robot_ip`` (or, with ``sim``, on a
    franky-sim server started here at ``q0``, default the profile's start pose), driven by the
    backend the robot profile names (:mod:`vmdsl.hardware.registry`; ``backend`` overrides it,
    e.g. ``"mujoco"``: the MuJoCo plant of ``scene`` with noise ``seed``); write the time
    series (streamed into ``timeseries.partial`` in row groups while running, as `vmdsl simulate`
    does), the switch log, ``metrics.json`` with what the task ``analyses`` found
    (:mod:`vmdsl.analysis`) and (``record``) a rerun recording into
    ``out_dir``, a :class:`vmdsl.outputs.RunFolder` opened (checked, locked) before connecting:
    new or empty, or with ``force`` an earlier run's folder. An unusable folder raises
    :class:`vmdsl.outputs.OutputError`; a file that cannot be written makes the result's exit
    code ``output_error``. ``connect_timeout`` / ``state_timeout`` [s]: None keeps the
    backend's defaults (:class:`~vmdsl.hardware.franka.FrankaConfig`'s). The state timeout,
    franky's watchdog and the deadline-miss limit follow the target
    (:func:`~vmdsl.hardware.franka.target_defaults`: a loopback address is a simulator)."""
    from vmdsl.analysis import Options, run_analyses
    from vmdsl.outputs import PARTIAL, RunFolder, estimate_bytes, write_outputs
    from vmdsl.runlog import DEFAULT_LOG_LEVEL, check_log_size
    from vmdsl.sim.energy import SplitFiller, split_groups

    backend_opener(mech.profile, backend)  # an unknown backend: a UserError before the folder is taken
    width = loop_log_width(mech)
    rows = check_log_size(duration, CONTROL_RATE, width, "--duration", streamed=True)
    folder = RunFolder.open(out_dir, force=force, need_bytes=estimate_bytes(rows, width, record),
                            command=" ".join(["vmdsl", *(meta or {}).get("argv", ["run"])]))
    if out is not None:
        print(folder.describe(), file=out, flush=True)
    result = None
    try:
        with ExitStack() as stack:
            target = Target(address=robot_ip, simulate=sim, realtime=realtime, connect_timeout=connect_timeout,
                            state_timeout=state_timeout, q0=q0, scene=scene, seed=seed)
            robot = open_backend(mech.profile, target, stack, name=backend)
            # the energy split: what acts on the robot apart from the followers' bookkeeping
            controller = MechanismController(mech, extra_groups=split_groups(True))

            def on_finish(log, result):
                if controller.contexts:
                    log.events.extend(ev.to_dict() for ev in controller.contexts[-1].events)
                log.meta.update(meta or {})
                log.meta.update({"backend": robot.describe().get("backend"), "robot_ip": robot_ip, "sim": sim,
                                 "status": result.status, "reason": result.reason})
                found = run_analyses(analyses, log, mech, Options(duration, ok=result.status == "completed"))
                written = write_outputs(folder, log, mech, shapes=[], metrics=found.metrics, record=record,
                                        result=result, section=found.section)
                for error in written.errors:
                    result.fail_to_write(error)

            result = run(controller, robot, duration, folder.path, energy_bound=energy_bound,
                         on_finish=on_finish, out=out, meta=meta,
                         on_start=lambda log: log.fillers.append(SplitFiller(mech)),
                         max_deadline_misses=robot.max_deadline_misses,
                         partial=(folder.file(PARTIAL), DEFAULT_LOG_LEVEL))
    finally:  # INCOMPLETE stays unless every file is in place
        folder.close(complete=result is not None and result.write_error is None)
    return result
