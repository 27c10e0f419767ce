"""`shatterbox batch --executor ray`: the same table, videos and contact sheet as the local executor
(the physics columns equal); a failing run is reported and the other finishes; Ctrl-C still writes
the table and exits 130; a batch run again keeps its finished runs; a run whose node does not see
the output folder ships its files back; an unreachable --address, or no Ray installed, exits 2.

One local Ray serves the module: the tests in this process use it (run_batch finds Ray started),
the `shatterbox batch` processes join it with --address. The runs record tests/scenes/tiny_wall.toml
as tests/test_batch.py does (3 frames at 160x120, a few seconds each).
"""
import logging
import os
import socket
import subprocess
import sys
import time

import pytest
from conftest import ROOT, require_offscreen
from test_batch import FRAMES, HEAD, NAMES, SWEEP, folder, interrupted_batch, read_table, shatterbox_batch, write_batch  # noqa: F401
from test_record import read_video

from app.commands.batch import load_batch, report, run_batch
from app.commands.batch.ray_executor import TOKEN_PREFIX, RayExecutor
from app.commands.batch.report import PHYSICS_COLUMNS as PHYSICS

ray = pytest.importorskip("ray")

GOOD_AND_BAD = HEAD + '[[runs]]\nname = "good"\nscene = "tiny.toml"\n\n' \
                      '[[runs]]\nname = "bad"\nscene = "tiny.toml"\nmap = "half.png"\n'


@pytest.fixture(scope="module")
def address():
    """A local Ray for the module (two CPUs, its workers at normal priority, as the batch starts one)."""
    require_offscreen()
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             logging_level=logging.ERROR, _system_config={"worker_niceness": 0})
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def test_ray_sweep_gives_the_local_table_videos_and_contact_sheet(address, folder):
    path = write_batch(folder, HEAD + SWEEP)
    local = shatterbox_batch(path, "--jobs", 2, "--out", folder / "local")
    on_ray = shatterbox_batch(path, "--jobs", 2, "--out", folder / "ray", "--executor", "ray", "--address", address)
    assert local.returncode == 0, local.stderr
    assert on_ray.returncode == 0, on_ray.stderr
    _, local_table = read_table(folder / "local")
    rows, table = read_table(folder / "ray")
    assert [{k: r[k] for k in PHYSICS} for r in table] == [{k: r[k] for k in PHYSICS} for r in local_table]
    assert [r["run"] for r in rows] == NAMES and all(r["status"] == "ok" for r in table)
    out = folder / "ray"
    for name in NAMES:
        assert len(read_video(out / f"{name}.mp4")[0]) == FRAMES
        assert (out / f"{name}.final.png").is_file()
        assert (out / f"{name}.log").read_text().startswith("shatterbox record ")
    assert (out / "contact_sheet.png").is_file()
    assert not list(out.glob(TOKEN_PREFIX + "*"))  # the driver's token file is gone
    assert "2 of 2 runs ok" in on_ray.stderr and "Traceback" not in on_ray.stderr


def test_failing_run_on_ray_is_reported_and_the_other_finishes(address, folder):
    batch = load_batch(write_batch(folder, GOOD_AND_BAD), out=folder / "out")
    (folder / "half.png").unlink()  # checked when loading, gone when its run starts
    result = run_batch(batch, jobs=2, progress=False, executor="ray")
    assert result.exit_code == 1 and [r.status for r in result.results] == ["ok", "failed"]
    bad = result.results[1]
    assert bad.exit_code == 2 and "half.png" in bad.error and "fracture.map" in bad.error
    assert len(read_video(folder / "out" / "good.mp4")[0]) == FRAMES
    assert (folder / "out" / "contact_sheet.png").is_file()
    assert "1 of 2 runs ok" in report(result) and "failed run bad" in report(result)
    assert ray.is_initialized()  # the caller's Ray: used, not shut down


def test_ctrl_c_stops_ray_runs_and_still_writes_the_table(address, folder):
    out = folder / "out"
    code, stderr, why = interrupted_batch(folder, out, "--executor", "ray", "--address", address)
    assert code == 130, why
    rows, _ = read_table(out)
    assert [(r["run"], r["status"], r["exit_code"]) for r in rows] == [(NAMES[0], "interrupted", "130")]
    assert "not started: " + NAMES[1] in stderr
    # the task passed the stop on to its run, which said so (mid-build, or after some frames)
    assert "shatterbox: interrupted" in (out / f"{NAMES[0]}.log").read_text()
    assert (out / "contact_sheet.png").is_file()


def test_a_ray_batch_run_again_keeps_its_finished_runs(address, folder):
    path, out = write_batch(folder, GOOD_AND_BAD), folder / "out"
    half = (folder / "half.png").read_bytes()
    batch = load_batch(path, out=out)
    (folder / "half.png").unlink()
    first = run_batch(batch, jobs=1, progress=False, executor="ray")
    assert [r.status for r in first.results] == ["ok", "failed"]
    stamp = (out / "good.mp4").stat().st_mtime_ns
    (folder / "half.png").write_bytes(half)
    second = run_batch(load_batch(path, out=out), jobs=1, progress=False, executor="ray")
    assert second.exit_code == 0 and [run.name for run in second.kept] == ["good"]
    assert [r.status for r in second.results] == ["ok", "ok"] and (out / "good.mp4").stat().st_mtime_ns == stamp
    assert len(read_video(out / "bad.mp4")[0]) == FRAMES


def test_a_run_on_a_node_without_the_folder_ships_its_files_back(address, folder):
    out = folder / "out"
    batch = load_batch(write_batch(folder, HEAD + '[[runs]]\nname = "shipped"\nscene = "tiny.toml"\n'), out=out)
    result = run_batch(batch, progress=False, executor=RayExecutor(jobs=1, ship_files=True))
    assert result.exit_code == 0, report(result)
    assert len(read_video(out / "shipped.mp4")[0]) == FRAMES and (out / "shipped.final.png").is_file()
    _, table = read_table(out)
    summary = result.results[0].summary
    assert summary["completed"] and summary["video_path"] == str(out / "shipped.mp4")  # not the node's temp folder
    assert table[0]["bonds_broken"] == summary["bonds_broken"] > 0
    assert (out / "shipped.log").read_text().startswith("shatterbox record ")


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_address_exits_2_with_one_line(folder):
    started = time.monotonic()
    proc = shatterbox_batch(write_batch(folder, HEAD + SWEEP), "--executor", "ray",
                            "--address", f"127.0.0.1:{_closed_port()}", "--out", folder / "out", timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]  # one line, no Ray retries or traceback
    assert "cannot reach the Ray cluster at 127.0.0.1:" in proc.stderr
    assert time.monotonic() - started < 30 and not list((folder / "out").glob("*.mp4"))


def test_without_ray_installed_exits_2_saying_what_to_install(folder, tmp_path):
    hidden = tmp_path / "no_ray"
    (hidden / "ray").mkdir(parents=True)
    (hidden / "ray" / "__init__.py").write_text("raise ImportError('No module named ray')\n")
    proc = subprocess.run([sys.executable, "-m", "app", "batch", str(write_batch(folder, HEAD + SWEEP)),
                           "--executor", "ray", "--out", str(folder / "out")], cwd=ROOT, capture_output=True,
                          text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(hidden)})
    assert proc.returncode == 2, proc.stderr
    assert "pip install 'shatterbox[cluster]'" in proc.stderr and "Traceback" not in proc.stderr
    assert not (folder / "out").exists()  # nothing ran, nothing written
