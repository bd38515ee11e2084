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


def run_on_robot(mech, robot_ip: str | None, duration: float, out_dir: Path, *, sim: bool = False,
                 realtime: str = "enforce", energy_bound: float = DEFAULT_ENERGY_BOUND,
                 record: bool = True, out: TextIO | None = sys.stderr, meta: dict | None = None,
                 q0=None, connect_timeout: float | None = None, state_timeout: float | None = None) -> RunResult:
    """Run ``mech`` for ``duration`` [s] on the robot at ``robot_ip`` (or, with ``sim``, on a
    franky-sim server started here at ``q0``, default the profile's start pose); write the time series, the
    switch log and (``record``) a rerun recording into ``out_dir``. ``connect_timeout`` /
    ``state_timeout`` [s]: None keeps :class:`FrankaConfig`'s defaults. The state timeout and
    the deadline-miss limit follow the target (:func:`~vmdsl.hardware.franka.target_defaults`:
    a loopback address is a simulator)."""
    from vmdsl.hardware.simserver import SimServer

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with ExitStack() as stack:
        if sim:
            server = stack.enter_context(SimServer(robot_ip, q0=mech.profile.q_start if q0 is None else q0))
            robot_ip = server.hostname
            realtime = "ignore"
        timeouts = {"connect_timeout": connect_timeout} if connect_timeout is not None else {}
        config = FrankaConfig(realtime=realtime, state_timeout=state_timeout, **timeouts)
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
            log_groups = staticmethod(mech.log_groups)
            write_log = staticmethod(mech.write_log)

        def on_finish(log, result):
            if contexts:
                log.events.extend(ev.to_dict() for ev in contexts[-1].events)
            log.meta.update(meta or {})
            log.meta.update({"backend": "franka", "robot_ip": robot_ip, "sim": sim, "status": result.status,
                             "reason": result.reason})
            if record:
                from vmdsl.outputs import write_outputs

                write_outputs(out_dir, log, mech, shapes=[], metrics=None, announce=out)

        result = run(Recorded(), backend, duration, out_dir, energy_bound=energy_bound, on_finish=on_finish,
                     out=out, meta=meta, max_deadline_misses=backend.target.max_deadline_misses)
    return result
