"""Every exit code of the ``vmdsl`` command, in one table: the CLI, `vmdsl simulate` and the
hardware loop all take their codes from here, and ``docs/cli.md`` shows the same table (a test
compares them).

Ranges: 0 success; 1-9 errors before (or instead of) a run; 10-19 a run refused before its
first torque; 20-39 a run stopped early or without a result; 130 interrupted. A new stop
reason is one line in :data:`TABLE` (and one row in ``docs/cli.md``); free codes: 8-9, 16-19,
34-39.
"""

from __future__ import annotations

from dataclasses import dataclass

#: The kinds of outcome, in the order of the table.
KINDS = ("success", "error", "refused", "stopped", "failed", "interrupted")


@dataclass(frozen=True)
class ExitCode:
    """One outcome. name: the reason key (as in ``metrics.json``'s ``reason``); code: the
    process exit status; kind: one of :data:`KINDS`; commands: the commands that end this way;
    meaning: one line."""

    code: int
    name: str
    kind: str
    commands: str
    meaning: str


TABLE: tuple[ExitCode, ...] = (
    ExitCode(0, "completed", "success", "all",
             "check: no errors; simulate, run: ran for the requested duration, files written"),
    ExitCode(1, "input_error", "error", "all",
             "the .vm file, a parameter (--params, --set) or a scene does not check"),
    ExitCode(2, "usage_error", "error", "all",
             "a command-line option is missing, malformed or outside its range"),
    ExitCode(3, "internal_error", "error", "all",
             "a bug in vmdsl (VMDSL_DEBUG=1 shows the traceback; run: traceback.txt)"),
    ExitCode(4, "output_error", "error", "compile, simulate, run",
             "the output folder cannot be used, or a file of the run could not be written"),
    ExitCode(5, "output_locked", "error", "simulate, run",
             "another run is writing into the output folder"),
    ExitCode(6, "output_not_empty", "error", "simulate, run",
             "the output folder holds an earlier run (--force replaces it)"),
    ExitCode(7, "no_display", "error", "replay",
             "no display for the native viewer: use --web (a browser) or --screenshot PNG"),
    ExitCode(10, "bad_config", "refused", "run",
             "controller, backend or limits do not fit (joint count, log names, bad limits)"),
    ExitCode(11, "connect_failed", "refused", "run",
             "cannot connect (address, FCI not active, no RT kernel with enforce)"),
    ExitCode(12, "connect_timeout", "refused", "run",
             "the robot did not answer within the connect timeout"),
    ExitCode(13, "initial_state", "refused", "run",
             "start state not finite, near a joint limit or moving too fast"),
    ExitCode(14, "initial_energy", "refused", "run",
             "initial stored energy above the bound (--max-energy)"),
    ExitCode(15, "initial_torque", "refused", "run",
             "first torque not finite or above tau_max"),
    ExitCode(20, "nonfinite_state", "stopped", "run", "NaN/inf in q or dq"),
    ExitCode(21, "nonfinite_torque", "stopped", "run", "the controller returned NaN/inf"),
    ExitCode(22, "joint_position_limit", "stopped", "simulate, run",
             "a joint within its margin of a position limit"),
    ExitCode(23, "joint_velocity_limit", "stopped", "simulate, run",
             "a joint moves faster than its velocity limit allows"),
    ExitCode(24, "energy_bound", "stopped", "run", "stored energy above the bound (monitor_energy)"),
    ExitCode(25, "deadline_misses", "stopped", "run", "too many deadline misses within miss_window"),
    ExitCode(26, "controller_error", "stopped", "simulate, run",
             "the controller raised or returned a bad shape"),
    ExitCode(27, "connection_lost", "stopped", "run",
             "robot state stopped arriving, or a network error"),
    ExitCode(28, "robot_error", "stopped", "run",
             "the robot left torque control (reflex, user stop, watchdog)"),
    ExitCode(29, "reflex", "stopped", "simulate",
             "the simulated arm's reflex (contact or torque beyond the robot's thresholds)"),
    ExitCode(30, "unstable", "stopped", "simulate, run",
             "the mechanism's virtual integration is numerically unstable"),
    ExitCode(31, "non_finite", "stopped", "simulate", "the simulated state became NaN/inf"),
    ExitCode(32, "bad_command", "stopped", "simulate", "a torque command to the plant is not finite"),
    ExitCode(33, "no_cycles", "failed", "simulate",
             "ran for the duration, but with no complete cutting cycle"),
    ExitCode(130, "interrupted", "interrupted", "simulate, run",
             "Ctrl-C (SIGINT) or SIGTERM; the files hold the run up to then, marked partial"),
)

BY_NAME: dict[str, ExitCode] = {e.name: e for e in TABLE}

OK = BY_NAME["completed"].code
INPUT_ERROR = BY_NAME["input_error"].code
USAGE_ERROR = BY_NAME["usage_error"].code
INTERNAL_ERROR = BY_NAME["internal_error"].code
OUTPUT_ERROR = BY_NAME["output_error"].code
OUTPUT_LOCKED = BY_NAME["output_locked"].code
OUTPUT_NOT_EMPTY = BY_NAME["output_not_empty"].code
INTERRUPTED = BY_NAME["interrupted"].code


def code_of(name: str) -> int:
    """The exit code of the outcome ``name`` (a key of :data:`BY_NAME`)."""
    try:
        return BY_NAME[name].code
    except KeyError:
        raise KeyError(f"no exit code for the outcome {name!r}: add it to vmdsl.exitcodes.TABLE "
                       f"and docs/cli.md") from None


def for_command(command: str) -> list[ExitCode]:
    """The outcomes of one command (``check``, ``simulate``, ``run``, ...)."""
    return [e for e in TABLE if e.commands == "all" or command in e.commands.split(", ")]


class UserError(Exception):
    """A user mistake or an environment problem the user can fix: reported as one
    ``error:`` line (plus a ``hint:``), never as an internal error. ``outcome`` names the
    exit code (a key of :data:`BY_NAME`)."""

    outcome = "usage_error"

    def __init__(self, message: str, hint: str | None = None, outcome: str | None = None):
        super().__init__(message)
        self.message = message
        self.hint = hint
        if outcome is not None:
            self.outcome = outcome

    @property
    def exit_code(self) -> int:
        return code_of(self.outcome)

    def render(self, prog: str) -> str:
        text = f"{prog}: error: {self.message}"
        return text + (f"\n  hint: {self.hint}" if self.hint else "")
