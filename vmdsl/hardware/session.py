"""`vmdsl run`: a compiled mechanism on a Franka arm (or a franky-sim server), recorded.

The mechanism object is the same one `vmdsl simulate` uses; only the backend differs.
"""

from __future__ import annotations

import sys
from contextlib import ExitStack
from pathlib import Path
from typing import TextIO

from vmdsl.hardware.franka import FrankaBackend, FrankaConfig
from vmdsl.hardware.loop import RunResult, run

DEFAULT_ENERGY_BOUND = 50.0  # [J] refuse to start above this stored energy
CONTROL_RATE = 1000.0  # [Hz] of a Franka arm


def loop_log_width(mech) -> int:
    """Values per tick the loop logs at most: t, q, dq, tau, wrench, tau_ext, the torque
    request, four timings and the energy (see ``_Runner._prepare``), plus the mechanism's."""
    return 5 * mech.profile.nq + 12 + sum(mech.log_groups().values())


def run_on_robot(mech, robot_ip: str | None, duration: float, out_dir: Path, *, sim: bool = False,
                 realtime: str = "enforce", energy_bound: float = DEFAULT_ENERGY_BOUND,
                 record: bool = True, out: TextIO | None = sys.stderr, meta: dict | None = None,
                 q0=None, force: bool = False, connect_timeout: float | None = None,
                 state_timeout: float | None = None) -> RunResult:
    """Run ``mech`` for ``duration`` [s] on the robot at ``robot_ip`` (or, with ``sim``, on a
    franky-sim server started here at ``q0``, default the profile's start pose); write the time
    series, the switch log, ``metrics.json`` and (``record``) a rerun recording into
    ``out_dir``, a :class:`vmdsl.outputs.RunFolder` opened (checked, locked) before connecting:
    new or empty, or with ``force`` an earlier run's folder. An unusable folder raises
    :class:`vmdsl.outputs.OutputError`; a file that cannot be written makes the result's exit
    code ``output_error``. ``connect_timeout`` / ``state_timeout`` [s]: None keeps
    :class:`FrankaConfig`'s defaults. The state timeout, franky's watchdog and the
    deadline-miss limit follow the target (:func:`~vmdsl.hardware.franka.target_defaults`: a
    loopback address is a simulator)."""
    from vmdsl.hardware.simserver import SimServer
    from vmdsl.outputs import RunFolder, estimate_bytes, write_outputs
    from vmdsl.runlog import check_log_size

    width = loop_log_width(mech)
    rows = check_log_size(duration, CONTROL_RATE, width, "--duration")
    folder = RunFolder.open(out_dir, force=force, need_bytes=estimate_bytes(rows, width, record),
                            command=" ".join(["vmdsl", *(meta or {}).get("argv", ["run"])]))
    if out is not None:
        print(folder.describe(), file=out, flush=True)
    result = None
    try:
        with ExitStack() as stack:
            if sim:
                server = stack.enter_context(SimServer(robot_ip, q0=mech.profile.q_start if q0 is None else q0))
                robot_ip = server.hostname
                realtime = "ignore"
            timeouts = {"connect_timeout": connect_timeout} if connect_timeout is not None else {}
            profile = mech.profile  # the collision reflex thresholds: the profile's, as in simulation
            reflex = {k: v for k, v in (("torque_threshold", profile.reflex_torque),
                                        ("force_threshold", profile.reflex_force)) if v is not None}
            config = FrankaConfig(realtime=realtime, state_timeout=state_timeout, **timeouts, **reflex)
            backend = FrankaBackend(robot_ip, config)
            contexts = []

            class Recorded:
                """The mechanism, remembering the context the loop runs on (for the switch log)."""

                profile = mech.profile

                def new_context(self, q0):
                    ctx = mech.new_context(q0)
                    contexts.append(ctx)
                    return ctx

                step = staticmethod(mech.step)
                stored_energy = staticmethod(mech.stored_energy)
                robot_energy = staticmethod(mech.robot_energy)
                log_groups = staticmethod(mech.log_groups)
                write_log = staticmethod(mech.write_log)

            def on_finish(log, result):
                if contexts:
                    log.events.extend(ev.to_dict() for ev in contexts[-1].events)
                log.meta.update(meta or {})
                log.meta.update({"backend": "franka", "robot_ip": robot_ip, "sim": sim, "status": result.status,
                                 "reason": result.reason})
                written = write_outputs(folder, log, mech, shapes=[], metrics=None, record=record, result=result)
                for error in written.errors:
                    result.fail_to_write(error)

            result = run(Recorded(), backend, duration, folder.path, energy_bound=energy_bound,
                         on_finish=on_finish, out=out, meta=meta,
                         max_deadline_misses=backend.target.max_deadline_misses)
    finally:  # INCOMPLETE stays unless every file is in place
        folder.close(complete=result is not None and result.write_error is None)
    return result
