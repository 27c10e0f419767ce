"""`shatterbox batch --executor ray`: each run a Ray task that starts `python -m app record ARGS...`
on a node of a Ray cluster, exactly the process the local executor starts (executors.py).

Ray is imported only here, so `--executor local` never needs it. Without an address, a local Ray is
started for the batch (sized so `jobs` runs fit at once) and shut down after it; with one ('auto',
'HOST:PORT', 'ray://HOST:10001') the batch joins that running cluster and leaves it running.

Files: a task whose node sees the batch's output folder (this machine, or a folder every node
mounts) writes into it as a local run does. The driver puts a token file in the folder; a node that
does not find it records into a temporary folder of its own and returns the run's files, which the
driver writes into the output folder. Inputs are not shipped: the scene and map files and the
folder the batch was started from must be at the same paths on every node (the same checkout).

Resources: a run reserves max(1, the cluster's CPUs // jobs) CPUs (at most one node's) and gets
as many threads (SHATTERBOX_CPU_THREADS, LP_NUM_THREADS), as a local run gets cpu_count // jobs.

Stopping: `interrupt()` is `ray.cancel`, which raises KeyboardInterrupt in the task; the task
forwards SIGINT to its run and waits up to STOP_GRACE_S while the run closes its video; a second
cancel (`kill()`) makes it kill the run, and only then is the task itself force-cancelled.
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from app.commands.batch.executors import STOP_GRACE_S, ExecutorError, run_env, start_record

POLL_S = 0.1          # a cancel lands in the task between bytecodes, never inside a blocking wait
CONNECT_TIMEOUT_S = 5.0
SHIP_S = 30.0         # beyond STOP_GRACE_S: an interrupted run's files on their way back
KILL_WAIT_S = 5.0
TOKEN_PREFIX = ".shatterbox-ray-"
CLIENT_PORT = 10001   # Ray Client's default port (ray://HOST)
# what a node other than the driver's takes from the driver's environment
DRIVER_ENV_PREFIXES = ("SHATTERBOX_", "LP_")


@dataclass(frozen=True)
class TaskSpec:
    """What a run's task needs on its node: the record command and where the driver's files are."""
    argv: tuple           # the `shatterbox record` arguments (BatchRun.record_argv)
    command_line: str     # the log's first line
    log_name: str
    out_dir: str          # the output folder, absolute on the driver's machine
    token: str            # a file in out_dir that only a node seeing the folder finds
    cwd: str              # the driver's working folder: the command's relative paths start there
    driver_host: str
    driver_env: dict
    threads: int
    ship: Optional[bool]  # None: ship the files back only from a node that does not see out_dir


@dataclass(frozen=True)
class TaskOutcome:
    exit_code: int
    files: Optional[dict]  # path relative to the output folder -> bytes, when shipped back
    host: str


def record_on_node(spec: TaskSpec) -> TaskOutcome:
    """The Ray task: run the record command on this node, into the output folder or a temporary one."""
    out_dir = Path(spec.out_dir)
    ship = spec.ship if spec.ship is not None else not (out_dir / spec.token).is_file()
    work = Path(tempfile.mkdtemp(prefix="shatterbox-run-")) if ship else out_dir
    argv = _out_into(list(spec.argv), work) if ship else list(spec.argv)
    try:
        with open(work / spec.log_name, "w", encoding="utf-8") as log:
            log.write(spec.command_line + "\n")
            log.flush()
            if os.path.isdir(spec.cwd):
                code = _wait_or_stop(start_record(argv, log, _node_env(spec), cwd=spec.cwd))
            else:
                log.write(f"shatterbox: the batch's working folder {spec.cwd} is not on node {socket.gethostname()}: "
                          f"every node needs the project at the same path\n")
                code = 2
        files = _shipped_files(work, spec.argv) if ship else None
    finally:
        if ship:
            shutil.rmtree(work, ignore_errors=True)
    return TaskOutcome(code, files, socket.gethostname())


def _wait_or_stop(proc: subprocess.Popen) -> int:
    try:
        return _poll(proc)
    except KeyboardInterrupt:  # ray.cancel: stop the run as Ctrl-C stops a local one
        proc.send_signal(signal.SIGINT)
        try:
            return _poll(proc, timeout=STOP_GRACE_S)
        except (KeyboardInterrupt, subprocess.TimeoutExpired):  # a second cancel, or past the grace period
            proc.kill()
            return proc.wait()


def _poll(proc: subprocess.Popen, timeout: Optional[float] = None) -> int:
    deadline = None if timeout is None else time.monotonic() + timeout
    while proc.poll() is None:
        if deadline is not None and time.monotonic() > deadline:
            raise subprocess.TimeoutExpired(proc.args, timeout)
        time.sleep(POLL_S)
    return proc.returncode


def _node_env(spec: TaskSpec) -> dict:
    """The driver's environment on the driver's machine (as a local run has it); elsewhere the node's
    own, less the thread limit Ray sets for tasks, with the driver's shatterbox settings."""
    if socket.gethostname() == spec.driver_host:
        return run_env(spec.threads, spec.driver_env)
    base = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS" or k in spec.driver_env}
    base.update({k: v for k, v in spec.driver_env.items() if k.startswith(DRIVER_ENV_PREFIXES)})
    return run_env(spec.threads, base)


def _out_into(argv: list, folder: Path) -> list:
    """The record arguments with --out moved into `folder`, the same name."""
    i = argv.index("--out") + 1
    argv[i] = str(folder / Path(argv[i]).name) + ("/" if argv[i].endswith("/") else "")
    return argv


def _shipped_files(work: Path, argv: tuple) -> dict:
    """Every file the run left in `work`; its summary's video_path as the driver will have it."""
    files = {str(p.relative_to(work)): p.read_bytes() for p in sorted(work.rglob("*")) if p.is_file()}
    video = str(Path(argv[argv.index("--out") + 1]))
    for name, data in files.items():
        if name.endswith(".json"):
            try:
                summary = json.loads(data)
            except ValueError:
                continue
            if isinstance(summary, dict) and str(summary.get("video_path", "")).startswith(str(work)):
                files[name] = (json.dumps({**summary, "video_path": video}, indent=2) + "\n").encode("utf-8")
    return files


class RayJob:
    """A run's Ray task, as the runner's loop sees a job (executors.py)."""
    grace_s = STOP_GRACE_S + SHIP_S

    def __init__(self, ray, ref, run):
        self.ray, self.ref, self.run, self.started = ray, ref, run, time.perf_counter()
        self.exit_code: Optional[int] = None
        self.failure = ""
        self.host = ""
        self._ended = self._killed = False

    def done(self) -> bool:
        return self.wait(0)

    def interrupt(self):
        if not self._ended:
            self.ray.cancel(self.ref)

    def wait(self, timeout: float) -> bool:
        if not self._ended and self.ray.wait([self.ref], timeout=timeout)[0]:
            self._collect()
        return self._ended

    def kill(self):
        self._killed = True
        self.ray.cancel(self.ref)  # a second cancel: the task kills its run
        if not self.wait(KILL_WAIT_S):
            self.ray.cancel(self.ref, force=True)
            if not self.wait(KILL_WAIT_S):
                self._ended, self.failure = True, "its Ray task did not stop"

    def close(self):
        pass

    def _collect(self):
        self._ended = True
        try:
            outcome = self.ray.get(self.ref)
        except self.ray.exceptions.TaskCancelledError:
            self.failure = "killed" if self._killed else "cancelled before it started"
            return
        except self.ray.exceptions.RayTaskError as exc:  # record_on_node raised (an output folder it cannot write)
            self.failure = f"its Ray task failed: {_last_line(exc)}"
            return
        except self.ray.exceptions.RayError as exc:  # its worker or its node died
            self.failure = f"lost on the Ray cluster: {type(exc).__name__}: {_last_line(exc)}"
            return
        self.exit_code, self.host = outcome.exit_code, outcome.host
        if outcome.files is not None:
            _write_files(self.run.out_dir, outcome.files)


def _write_files(out_dir: Path, files: dict):
    for name, data in files.items():
        path = out_dir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


class RayExecutor:
    """Every run a Ray task (`record_on_node`), on a local Ray or a running cluster (`address`).
    ship_files: None ships a run's files back only from a node that does not see the output folder;
    True always does (as from another machine)."""
    name = "ray"

    def __init__(self, jobs: int, address: Optional[str] = None, ship_files: Optional[bool] = None):
        try:
            import ray
        except ImportError:
            raise ExecutorError("--executor ray needs Ray, which is not installed: "
                                "pip install 'shatterbox[cluster]'") from None
        self.ray, self.jobs, self.address, self.ship_files = ray, jobs, address, ship_files
        if address and not ray.is_initialized():
            check_reachable(address)  # now, before the batch writes anything
        self.cpus_per_run = 1
        self._owned = False
        self._tokens: dict = {}  # output folder -> its token file

    def __enter__(self):
        ray = self.ray
        if not ray.is_initialized():  # else the caller's own Ray session: used, left as it is
            self._init()
            self._owned = True
        nodes = [n["Resources"].get("CPU", 0) for n in ray.nodes() if n.get("Alive")]
        total = ray.cluster_resources().get("CPU", 1)
        self.cpus_per_run = max(1, min(int(total // self.jobs), int(max(nodes, default=1))))
        self._remote = ray.remote(record_on_node).options(num_cpus=self.cpus_per_run, max_retries=0)
        return self

    def _init(self):
        # Ray's own logs stay off the terminal: its INFO lines, and the tasks' output (each run has its log)
        quiet = dict(log_to_driver=False, logging_level=logging.ERROR)
        if not self.address:
            # worker_niceness 0: Ray runs its workers (so the runs) at nice 15 by default, and a local run
            # at nice 15 crawls while Ray's own processes start up beside it
            self.ray.init(address="local", num_cpus=max(os.cpu_count() or 1, self.jobs), include_dashboard=False,
                          _system_config={"worker_niceness": 0}, **quiet)
            return
        # Ray Client's gRPC otherwise notes every fork (the final frames' ffmpeg) on the terminal
        os.environ.setdefault("GRPC_VERBOSITY", "ERROR")
        try:
            self.ray.init(address=self.address, **quiet)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            raise ExecutorError(f"cannot join the Ray cluster at {self.address}: {_one_line(exc)}") from None

    def __exit__(self, *exc):
        for token in self._tokens.values():
            token.unlink(missing_ok=True)
        if self._owned:
            self.ray.shutdown()
        return False

    def start(self, run, command_line: str) -> RayJob:
        out = run.out_dir.resolve()
        # an earlier attempt's video goes now: shipped files arrive only when the run ends
        if run.video.is_dir():
            shutil.rmtree(run.video)
        else:
            run.video.unlink(missing_ok=True)
        spec = TaskSpec(argv=tuple(run.record_argv()), command_line=command_line, log_name=run.log.name,
                        out_dir=str(out), token=self._token(out).name, cwd=os.getcwd(),
                        driver_host=socket.gethostname(), driver_env=dict(os.environ), threads=self.cpus_per_run,
                        ship=self.ship_files)
        return RayJob(self.ray, self._remote.remote(spec), run)

    def _token(self, out: Path) -> Path:
        if out not in self._tokens:
            token = out / f"{TOKEN_PREFIX}{uuid.uuid4().hex}"
            token.write_text("a node that sees this file writes the batch's runs here\n", encoding="utf-8")
            self._tokens[out] = token
        return self._tokens[out]


def check_reachable(address: str):
    """ExecutorError (exit 2) at once for an address nothing listens on, where Ray itself would retry
    for a minute or more."""
    hostport = address[len("ray://"):] if address.startswith("ray://") else address
    if address == "auto":
        try:
            from ray._private.services import canonicalize_bootstrap_address_or_die
            hostport = canonicalize_bootstrap_address_or_die("auto")
        except ConnectionError:
            raise ExecutorError("--address auto: no running Ray cluster found on this machine "
                                "(start one with `ray start --head`)") from None
        except Exception:  # noqa: BLE001  (Ray's private helper moved: let ray.init find out)
            return
    host, _, port = hostport.rpartition(":")
    if not host:
        host, port = hostport, str(CLIENT_PORT) if address.startswith("ray://") else ""
    if not port.isdigit():
        raise ExecutorError(f"--address {address}: expected 'auto', HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise ExecutorError(f"cannot reach the Ray cluster at {address}: {exc.strerror or exc} "
                            f"(is `ray start --head` running there?)") from None


def _one_line(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__


def _last_line(exc: Exception) -> str:
    """A Ray error's last line: the exception under its traceback."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[-1] if lines else type(exc).__name__
