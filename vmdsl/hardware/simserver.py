"""Start and stop a franky-sim server (MuJoCo, headless) for tests and demos.

franky-sim speaks the real libfranka network protocol, so :class:`~vmdsl.hardware.franka.
FrankaBackend` drives it exactly like an FR3. Each server binds its own loopback address
(TCP 1337 for the robot, 1338 for the gripper); a second server on the same address is
refused, so :func:`free_loopback_address` probes for an unused one.

The server runs in a child process in its own session (a Ctrl-C in the terminal reaches the
controller, not the simulated robot) and dies with its parent (``PR_SET_PDEATHSIG`` plus a
parent-pid check). As a script::

    python -m vmdsl.hardware.simserver --hostname 127.0.0.5 [--q0 0,-0.3,0,-2.2,0,1.9,0.785]

which is ``python -m franky_sim.run_server -s mujoco --hostname 127.0.0.5`` with a chosen
start pose and clean SIGTERM/SIGINT handling.
"""

from __future__ import annotations

import argparse
import atexit
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

READY = "VMDSL_SIMSERVER_READY"
BIND_FAILED = "VMDSL_SIMSERVER_BIND_FAILED"
EXIT_BIND_FAILED = 3
ROBOT_PORT = 1337
GRIPPER_PORT = 1338
_REPO_ROOT = Path(__file__).resolve().parent.parent.parent


class SimServerError(Exception):
    """The franky-sim server did not come up; the message says why (with its log's tail)."""


def address_free(hostname: str) -> bool:
    """True if nothing listens on ``hostname``'s robot and gripper ports."""
    for port in (ROBOT_PORT, GRIPPER_PORT):
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((hostname, port))
        except OSError:
            return False
        finally:
            sock.close()
    return True


def free_loopback_address(exclude: set[str] = frozenset(), rng: random.Random | None = None) -> str:
    """A 127.0.X.Y address with free robot/gripper ports, from a random starting point (so
    parallel test sessions rarely pick the same one)."""
    rng = rng or random.Random()
    start = rng.randrange(254 * 150)
    for k in range(254 * 150):
        i = (start + k) % (254 * 150)
        host = f"127.0.{100 + i // 254}.{1 + i % 254}"
        if host not in exclude and address_free(host):
            return host
    raise SimServerError("no free loopback address in 127.0.100.1 .. 127.0.249.254")


class SimServer:
    """A franky-sim MuJoCo server in a child process.

    hostname: loopback address to bind, None to pick a free one; q0: start joint positions
    [rad] (None: franky-sim's default pose); startup_timeout [s]; log_path: where the
    server's output goes (default: a temporary file, removed by :meth:`stop`).

    Use as a context manager, or call :meth:`start` / :meth:`stop`. :meth:`kill` ends it
    abruptly (SIGKILL), like a crashed robot.
    """

    def __init__(
        self,
        hostname: str | None = None,
        *,
        q0=None,
        startup_timeout: float = 30.0,
        log_path: str | os.PathLike | None = None,
    ):
        self.hostname = hostname
        self.q0 = None if q0 is None else [float(v) for v in q0]
        if self.q0 is not None and len(self.q0) != 7:
            raise ValueError(f"q0 needs 7 joint positions [rad], got {len(self.q0)}")
        self.startup_timeout = startup_timeout
        self._own_log = log_path is None
        self.log_path = Path(log_path) if log_path is not None else None
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> "SimServer":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def start(self, attempts: int = 5) -> "SimServer":
        """Start the server and wait until it accepts connections. With ``hostname=None``,
        retries on another address if the chosen one was taken in the meantime."""
        tried: set[str] = set()
        fixed = self.hostname is not None
        for _ in range(attempts if not fixed else 1):
            host = self.hostname if fixed else free_loopback_address(tried)
            tried.add(host)
            if self._launch(host):
                self.hostname = host
                atexit.register(self.stop)  # no stray server or log if the caller forgets
                return self
        raise SimServerError(
            f"could not start franky-sim on {', '.join(sorted(tried))}: address already in use "
            "(another server runs there; pass hostname=None to pick a free one)"
        )

    def _launch(self, host: str) -> bool:
        if self._own_log:
            fd, name = tempfile.mkstemp(prefix="franky-sim-", suffix=".log")
            os.close(fd)
            self.log_path = Path(name)
        cmd = [sys.executable, "-u", "-m", "vmdsl.hardware.simserver", "--hostname", host]
        cmd += ["--parent-pid", str(os.getpid())]
        if self.q0 is not None:
            # one argument: a first angle like -0.3 would otherwise read as an option
            cmd += ["--q0=" + ",".join(repr(float(v)) for v in self.q0)]
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            [str(_REPO_ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        )
        with open(self.log_path, "w") as log:
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
        deadline = time.monotonic() + self.startup_timeout
        while time.monotonic() < deadline:
            text = self._read_log()
            if READY in text:
                return True
            if self.proc.poll() is not None:
                if self.proc.returncode == EXIT_BIND_FAILED or BIND_FAILED in text:
                    self.proc = None  # the address was taken meanwhile: the caller tries another
                    if self._own_log:
                        self.log_path.unlink(missing_ok=True)
                    return False
                tail = self._log_tail()
                code = self.proc.returncode
                self.stop()
                raise SimServerError(f"franky-sim exited with code {code}: {tail}")
            time.sleep(0.02)
        tail = self._log_tail()
        self.stop()
        raise SimServerError(f"franky-sim did not start within {self.startup_timeout:.0f} s: {tail}")

    def _read_log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def _log_tail(self) -> str:
        lines = [ln for ln in self._read_log().splitlines() if ln.strip()]
        return " | ".join(lines[-3:]) or "no output"

    def kill(self) -> None:
        """End the server at once (SIGKILL), as if the robot had crashed."""
        if self.alive:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=5)

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the server (SIGTERM, then SIGKILL after ``timeout`` [s]). Idempotent."""
        atexit.unregister(self.stop)
        proc = self.proc
        if proc is not None and proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(timeout=timeout)
            except (subprocess.TimeoutExpired, ProcessLookupError):
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait(timeout=timeout)
        if self._own_log and self.log_path is not None:
            try:
                self.log_path.unlink()
            except OSError:
                pass


def _die_with_parent(parent_pid: int | None) -> None:
    """Ask Linux to SIGTERM us when the parent dies; return at once if it already has."""
    if parent_pid is None:
        return
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        sys.exit(0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Run a headless franky-sim (MuJoCo) FR3 server.")
    parser.add_argument("--hostname", required=True, help="loopback address to bind, e.g. 127.0.0.5")
    parser.add_argument("--q0", default=None, help="start joint positions [rad], comma separated")
    parser.add_argument("--parent-pid", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    _die_with_parent(args.parent_pid)

    import logging

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from franky_sim import SimulationServer
    from franky_sim.mujoco_simulator import MujocoSimulator

    robot_kwargs = {}
    if args.q0:
        robot_kwargs["initial_q"] = tuple(float(v) for v in args.q0.split(","))
        if len(robot_kwargs["initial_q"]) != 7:
            print("--q0 needs 7 values", flush=True)
            return 2
    server_box: list = []

    def on_signal(signum, frame):
        if server_box:
            server_box[0].running = False
        else:
            raise SystemExit(0)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    with MujocoSimulator(enable_visualization=False) as sim:
        sim.add_robot(**robot_kwargs)
        server = SimulationServer(sim, hostname_candidates=[args.hostname])
        try:
            server.init()
        except OSError as exc:
            print(f"{BIND_FAILED} {args.hostname}: {exc}", flush=True)
            server.cleanup()
            return EXIT_BIND_FAILED
        server_box.append(server)
        try:
            print(f"{READY} {args.hostname}", flush=True)
            server.run_forever()
        finally:
            server.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
