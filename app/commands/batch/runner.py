"""Running a batch: each run its own process, `python -m app record ARGS...` (exactly `shatterbox
record`), `jobs` at once, with a progress bar; Ctrl-C (or SIGTERM) stops the running runs. Where
the processes run is the executor's business (executors.py): child processes of this one (`local`),
or Ray tasks on a Ray cluster (`ray`, ray_executor.py); this loop is the same for both.

A process per run: Taichi is initialised once per process, and a crash then ends only its own run.
Its video's last frame is saved as `<run>.final.png`, for the contact sheet. Each run gets
SHATTERBOX_CPU_THREADS (and lavapipe's LP_NUM_THREADS) = cpu_count // jobs. A failed run is reported
with its log's tail, and the others go on. Ctrl-C stops the running runs (they close their videos)
and starts no more; the table and the contact sheet are still written for the runs done.

Resuming: a batch run again into the same folder keeps every run an earlier batch finished with the
same command (its log's first line), and records only the others, so an interrupted batch picks up
where it stopped. A finished run made with another command is never replaced silently: the batch
stops before running anything (exit 2) unless `--overwrite` says to re-record every run.
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from sim.scene import SceneError

from app.commands.batch.executors import ExecutorError, make_executor
from app.commands.batch.report import report, write_outputs
from app.commands.batch.runs import Batch, BatchRun, load_batch

POLL_S = 0.1
ERROR_TAIL_LINES = 6


@dataclass
class RunResult:
    run: BatchRun
    status: str                    # ok | failed | interrupted
    exit_code: Optional[int]
    error: str = ""                # the tail of the run's log when it did not finish
    summary: Optional[dict] = None
    wall_s: float = 0.0


@dataclass
class BatchResult:
    batch: Batch
    results: list                  # RunResult of every run started or kept, in batch order
    not_started: list              # BatchRun left when the batch was interrupted
    interrupted: bool
    wall_s: float
    kept: list = field(default_factory=list)  # BatchRun an earlier batch had finished: not re-recorded
    table_csv: Optional[Path] = None
    table_json: Optional[Path] = None
    contact_sheet: Optional[Path] = None
    rows: list = field(default_factory=list)

    @property
    def failed(self) -> list:
        return [r for r in self.results if r.status == "failed"]

    @property
    def exit_code(self) -> int:
        """130 interrupted, 1 a run failed, 0 all ok (the `shatterbox batch` exit code)."""
        return 130 if self.interrupted else 1 if self.failed else 0


def batch_command(args) -> int:
    """`shatterbox batch BATCH.toml [--jobs N] [--out DIR] [--quiet] [--executor local|ray] [--address ADDR]`;
    returns the exit code."""
    batch = load_batch(args.batch, out=args.out)
    try:
        result = run_batch(batch, jobs=args.jobs, progress=not args.quiet, overwrite=args.overwrite,
                           executor=args.executor, address=args.address)
    except ExecutorError as exc:
        print(f"shatterbox: error: {exc}", file=sys.stderr)
        return 2
    print(report(result), file=sys.stderr)
    return result.exit_code


def run_batch(batch: Batch, jobs: int = 1, progress: bool = True, overwrite: bool = False,
              executor="local", address: Optional[str] = None) -> BatchResult:
    """Record every run (`jobs` at once) but those an earlier batch finished in the same folder
    (all of them with `overwrite`), then write the table and the contact sheet. executor: 'local'
    (child processes), 'ray' (Ray tasks; `address` joins a running cluster, else a local Ray is
    started), or an executor object (executors.py); ExecutorError when it cannot start."""
    from tqdm import tqdm

    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    executor = make_executor(executor, jobs, address)  # before anything is written: a missing Ray says so first
    _make_out_dir(batch)
    done = [] if overwrite else _finished_earlier(batch)
    kept = [r.run for r in done]
    if kept:
        print(f"shatterbox: keeping {len(kept)} run(s) an earlier batch finished in {batch.out} "
              f"(--overwrite re-records them): {', '.join(run.name for run in kept)}", file=sys.stderr)
    pending, running = [run for run in batch.runs if all(run is not k for k in kept)], []
    interrupted = False
    t0 = time.perf_counter()
    bar = tqdm(total=len(pending), unit="run", desc=f"batch {batch.name}", file=sys.stderr,
               disable=not progress or None)
    with contextlib.ExitStack() as started, _sigterm_as_ctrl_c():
        try:
            if pending:  # a Ray executor starts (or joins) Ray here, and shuts it down on leaving
                started.enter_context(executor)
            while pending or running:
                while pending and len(running) < jobs:
                    running.append(_start(executor, pending.pop(0)))
                time.sleep(POLL_S)
                for job in [j for j in running if j.done()]:
                    running.remove(job)
                    done.append(_finish(job))
                    bar.update(1)
                    if done[-1].status != "ok":
                        bar.write(f"shatterbox: run {job.run.name} failed (exit code {job.exit_code}); "
                                  f"log: {job.run.log}", file=sys.stderr)
                        bar.set_postfix(failed=sum(r.status != "ok" for r in done))
        except KeyboardInterrupt:
            interrupted = True
            bar.write(f"shatterbox: interrupted; stopping {len(running)} running run(s), starting no more",
                      file=sys.stderr)
            _stop(running)
            done += [_finish(job, interrupted=True) for job in running]
        finally:
            bar.close()
    order = {id(run): i for i, run in enumerate(batch.runs)}
    done.sort(key=lambda r: order[id(r.run)])
    result = BatchResult(batch, done, pending, interrupted, time.perf_counter() - t0, kept=kept)
    write_outputs(result)
    return result


def _finished_earlier(batch: Batch) -> list:
    """RunResult of each run whose video and completed summary an earlier batch left in the folder
    with this very command; SceneError (exit 2) for a finished run made with another command."""
    rows = {}
    try:  # the earlier table, for the runs' times
        rows = {row["run"]: row for row in json.loads((batch.out / "summary.json").read_text(encoding="utf-8"))}
    except (OSError, ValueError, TypeError, KeyError):
        pass
    kept = []
    for run in batch.runs:
        summary = _read_summary(run)
        if summary is None or not summary.get("completed") or not run.video.exists():
            continue  # not finished: recorded again
        logged = _logged_command(run)
        if logged != command_line(run):
            raise SceneError(f"{run.video} holds a finished recording made by another command "
                             f"({logged or 'no log'}), not this run's; give --overwrite to replace it, or "
                             f"another --out", batch.source, run.key)
        if not run.final_frame.is_file():
            _save_final_frame(run)
        wall_s = rows.get(run.name, {}).get("run_time_s") or 0.0
        kept.append(RunResult(run, "ok", 0, "", summary, float(wall_s)))
    return kept


def command_line(run: BatchRun) -> str:
    """The run's command as its log's first line gives it."""
    return "shatterbox " + " ".join(_quote(a) for a in run.record_argv())


def _logged_command(run: BatchRun) -> Optional[str]:
    try:
        with open(run.log, encoding="utf-8", errors="replace") as f:
            return f.readline().rstrip("\n")
    except OSError:
        return None


def _read_summary(run: BatchRun) -> Optional[dict]:
    try:
        return json.loads(run.summary.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


@contextlib.contextmanager
def _sigterm_as_ctrl_c():
    """SIGTERM stops the batch as Ctrl-C does: the runs are in sessions of their own, so only the
    batch can stop them, and a killed batch would leave them running."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread, where Python cannot take signals
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _make_out_dir(batch: Batch):
    try:
        batch.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SceneError(f"cannot create the output folder {str(batch.out)!r}: {exc.strerror or exc}",
                         batch.source, "batch.out") from None
    if not os.access(batch.out, os.W_OK | os.X_OK):
        raise SceneError(f"the output folder {str(batch.out)!r} is not writable", batch.source, "batch.out")


def _start(executor, run: BatchRun):
    for stale in (run.summary, run.final_frame):  # a re-run must not report an old run's results
        stale.unlink(missing_ok=True)
    return executor.start(run, command_line(run))


def _quote(arg: str) -> str:
    return arg if re.fullmatch(r"[A-Za-z0-9._=+/:,-]+", arg) else "'" + arg.replace("'", "'\\''") + "'"


def _stop(running: list):
    for job in running:
        job.interrupt()  # record closes its video and writes its summary
    deadline = time.monotonic() + max((job.grace_s for job in running), default=0.0)
    for job in running:
        try:
            stopped = job.wait(timeout=max(0.1, deadline - time.monotonic()))
        except KeyboardInterrupt:  # a second Ctrl-C: no more waiting
            stopped = False
        if not stopped:
            job.kill()


def _finish(job, interrupted: bool = False) -> RunResult:
    job.close()
    code = job.exit_code
    _save_final_frame(job.run)
    summary = _read_summary(job.run)
    if code == 0 and summary is not None and summary.get("completed"):
        status = "ok"
    else:
        status = "interrupted" if interrupted or code == 130 else "failed"
    error = "" if status == "ok" else job.failure or _error_tail(job.run.log, code)
    return RunResult(job.run, status, code, error, summary, time.perf_counter() - job.started)


def _save_final_frame(run: BatchRun):
    """The last frame of the run's video (an interrupted one's too) as <run>.final.png."""
    import imageio.v2 as iio

    if run.setting("format") == "png":
        frames = sorted(run.video.glob("frame_*.png"))
        if frames:
            run.final_frame.write_bytes(frames[-1].read_bytes())
        return
    last = None
    try:
        with iio.get_reader(run.video) as reader:
            for last in reader:
                pass
    except Exception:  # noqa: BLE001  (no video, or a broken one: the run has no picture)
        return
    if last is not None:
        iio.imwrite(run.final_frame, last[..., :3])


def _error_tail(log: Path, code: Optional[int]) -> str:
    try:
        lines = [ln.rstrip() for ln in log.read_text(encoding="utf-8", errors="replace").splitlines() if ln.strip()]
    except OSError:
        lines = []
    lines = [ln for ln in lines[1:] if not ln.startswith("[Taichi]")][-ERROR_TAIL_LINES:]  # line 0: the command
    if code is not None and code < 0:
        lines.append(f"killed by signal {signal.Signals(-code).name}")
    elif not lines:
        lines.append(f"exit code {code}")
    return "\n".join(lines)
