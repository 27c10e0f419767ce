"""Where a batch's runs execute. Each run is `python -m app record ARGS...` in a process of its own,
whichever the executor; the executor only decides where that process runs:

- `local` (the default): a child process of the batch;
- `ray` (ray_executor.py): a Ray task that starts the same child process on a node of a Ray
  cluster (a local Ray started for the batch, or a running cluster joined with --address).

The runner's loop (runner.py) drives every executor through the same `Job`: `done()`,
`exit_code`, `interrupt()` (stop as Ctrl-C stops a run: it closes its video), `wait(timeout)`,
`kill()`, `close()`, and `failure` (why the run was lost, where its log cannot say).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

EXECUTORS = ("local", "ray")
STOP_GRACE_S = 60.0   # how long an interrupted run may take to close its video and write its summary
PACKAGE_ROOT = Path(__file__).resolve().parents[3]  # the folder that holds `app`, from any cwd


class ExecutorError(Exception):
    """The executor cannot run the batch (Ray not installed, a cluster out of reach): exit 2."""


def run_env(threads: int, base) -> dict:
    """The environment of a run: `base` with its share of the CPU threads, and this very `app` package."""
    env = dict(base)
    env["SHATTERBOX_CPU_THREADS"] = str(threads)
    env.setdefault("LP_NUM_THREADS", str(threads))  # lavapipe's render threads (software Vulkan)
    env["PYTHONUNBUFFERED"] = "1"  # a live log, to follow a long run
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(PACKAGE_ROOT), env.get("PYTHONPATH")) if p)
    return env


def record_command(argv: list) -> list:
    return [sys.executable, "-m", "app", *argv]


def start_record(argv: list, log, env: dict, cwd=None) -> subprocess.Popen:
    """`python -m app record ARGS...` writing into `log`, in a session of its own: Ctrl-C reaches the
    batch only, which then stops each run once. SIGINT is unblocked around the start (the child
    inherits the thread's signal mask): a Ray worker blocks it, and its child would never stop."""
    blocked = signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    try:
        return subprocess.Popen(record_command(argv), stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=env, cwd=cwd, start_new_session=True)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


class LocalJob:
    grace_s = STOP_GRACE_S
    failure = ""

    def __init__(self, run, command_line: str, env: dict):
        self.run, self.started = run, time.perf_counter()
        self.log = open(run.log, "w", encoding="utf-8")
        self.log.write(command_line + "\n")
        self.log.flush()
        self.proc = start_record(run.record_argv(), self.log, env)

    def done(self) -> bool:
        return self.proc.poll() is not None

    @property
    def exit_code(self) -> Optional[int]:
        return self.proc.returncode

    def interrupt(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)  # record closes its video and writes its summary

    def wait(self, timeout: float) -> bool:
        try:
            self.proc.wait(timeout=timeout)
            return True
        except subprocess.TimeoutExpired:
            return False

    def kill(self):
        self.proc.kill()
        self.proc.wait()

    def close(self):
        self.log.close()


class LocalExecutor:
    """Every run a child process of this one, `jobs` at once, each with cpu_count // jobs threads."""
    name = "local"

    def __init__(self, jobs: int):
        # the cores this process may use (affinity, cgroup quota), as a single run counts them:
        # the machine's count could give each run more threads than it has cores, and the frame
        # loop's threads spin while they wait for each other
        from sim.runtime import usable_cpu_count
        self.env = run_env(max(1, usable_cpu_count() // jobs), os.environ)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def start(self, run, command_line: str) -> LocalJob:
        return LocalJob(run, command_line, self.env)


def make_executor(executor, jobs: int, address: Optional[str] = None):
    """An executor by name ('local', 'ray'), or `executor` itself when it is one already."""
    if not isinstance(executor, str):
        return executor
    if executor not in EXECUTORS:
        raise ExecutorError(f"unknown executor {executor!r}; choose one of {', '.join(EXECUTORS)}")
    if executor == "local":
        if address:
            raise ExecutorError("--address joins a Ray cluster: give it with --executor ray")
        return LocalExecutor(jobs)
    from app.commands.batch.ray_executor import RayExecutor
    return RayExecutor(jobs, address)
