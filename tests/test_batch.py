"""`shatterbox batch`: a two-run sweep makes both videos, the contact sheet and the table; a failing
run is reported and the other still finishes; Ctrl-C still writes the table of the runs done; a
batch run again keeps the runs it finished and records the rest; bad
batch files exit 2 naming the file and the key; sweeps expand into named runs; the batch keys carry
unit, range and doc metadata, values are checked against it and docs/batch.md's key tables are made from it.

The rendering tests record the 120-element wall of tests/scenes/tiny_wall.toml for 3 frames at 160x120,
every run in its own process (a few seconds each); they are skipped without offscreen rendering.
"""
import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, SCENES, require_offscreen
from PIL import Image
from test_record import read_video

from app.commands.batch import docs as batch_docs
from app.commands.batch import load_batch, report, run_batch
from app.commands.batch.spec import BatchSection, RecordSettings, RunSection
from sim.scene import SceneError, SimSpec

W, H, FRAMES = 160, 120, 3
HEAD = f'[batch]\nname = "pair"\nframes = {FRAMES}\nfps = 30\nsize = "{W}x{H}"\n\n'
SWEEP = '[[runs]]\nscene = "tiny.toml"\nsweep = {"material.bond_break_strain" = [0.01, 0.05]}\n'
NAMES = ["tiny_bond_break_strain=0.01", "tiny_bond_break_strain=0.05"]


@pytest.fixture(scope="module")
def offscreen():
    require_offscreen()


@pytest.fixture
def folder(tmp_path):
    """A folder with the tiny scene and a small brittleness map in it."""
    (tmp_path / "tiny.toml").write_text((SCENES / "tiny_wall.toml").read_text())
    Image.fromarray(np.tile(np.uint8([0, 255]).repeat(16), (32, 1))).save(tmp_path / "half.png")
    return tmp_path


def write_batch(folder, text, name="batch.toml"):
    path = folder / name
    path.write_text(text)
    return path


def shatterbox_batch(path, *flags, timeout=300):
    return subprocess.run([sys.executable, "-m", "app", "batch", str(path), *map(str, flags)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def interrupted_batch(folder, out, *flags, **popen):
    """Start the two-run sweep at 400 frames (long enough that the Ctrl-C lands mid-run even though a
    frame of the tiny wall steps in ~25 ms), send SIGINT once its first run has started:
    (exit code, stderr, what to show if the code is wrong: the signal that ended the batch, its
    stderr and the first run's log; Python's fault handler prints the stack of a process that
    aborts)."""
    path = write_batch(folder, HEAD.replace(f"frames = {FRAMES}", "frames = 400") + SWEEP)
    proc = subprocess.Popen([sys.executable, "-m", "app", "batch", str(path), "--out", str(out), "--quiet",
                             *map(str, flags)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONFAULTHANDLER="1"), **popen)
    first_log = out / f"{NAMES[0]}.log"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and "Starting on arch" not in (first_log.read_text() if first_log.exists() else ""):
        time.sleep(0.2)
    time.sleep(2.0)  # into the compile or the recording: either way the run ends interrupted
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=180)
    code = proc.returncode
    ended = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit {code}"
    log = first_log.read_text() if first_log.exists() else "(none)"
    why = f"the batch: {ended}\n--- its stderr:\n{stderr}\n--- {first_log.name}:\n{log}"
    # a Ray driver's own log (the batch with --executor ray), where Ray's C++ says why it aborted
    for ray_log in Path("/tmp/ray/session_latest/logs").glob(f"python-core-driver-*_{proc.pid}.log"):
        why += f"\n--- {ray_log}:\n" + "\n".join(ray_log.read_text(errors="replace").splitlines()[-40:])
    return code, stderr, why


def read_table(out):
    with open(out / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return rows, json.loads((out / "summary.json").read_text())


def test_two_run_batch_makes_videos_contact_sheet_and_table(offscreen, folder):
    out = folder / "out"
    proc = shatterbox_batch(write_batch(folder, HEAD + SWEEP), "--jobs", 2, "--out", out)
    assert proc.returncode == 0, proc.stderr
    for name in NAMES:
        frames, meta = read_video(out / f"{name}.mp4")
        assert len(frames) == FRAMES and frames[-1].shape == (H, W, 3)
        assert json.loads((out / f"{name}.json").read_text())["completed"] is True
        assert np.asarray(Image.open(out / f"{name}.final.png")).shape == (H, W, 3)
    sheet = Image.open(out / "contact_sheet.png")
    assert sheet.width >= 2 * W and sheet.height > H and np.asarray(sheet).std() > 5
    rows, table = read_table(out)
    assert [r["run"] for r in rows] == NAMES == [r["run"] for r in table]
    assert all(r["status"] == "ok" and r["exit_code"] == 0 for r in table)
    assert [r["material.bond_break_strain"] for r in table] == [0.01, 0.05]
    assert all(r["elements"] > 100 and r["video_frames"] == FRAMES and r["render_time_per_frame_s"] > 0 for r in table)
    assert table[0]["bonds_broken"] > table[1]["bonds_broken"]  # weaker bonds break more
    assert rows[0]["video"] == str(out / f"{NAMES[0]}.mp4") and rows[0]["scene"] == "tiny.toml"
    assert "2 of 2 runs ok" in proc.stderr


def test_failing_run_is_reported_and_the_others_finish(offscreen, folder):
    text = HEAD + '[[runs]]\nname = "good"\nscene = "tiny.toml"\n\n' \
                  '[[runs]]\nname = "bad"\nscene = "tiny.toml"\nmap = "half.png"\n'
    batch = load_batch(write_batch(folder, text), out=folder / "out")
    (folder / "half.png").unlink()  # checked when loading, gone when its run starts
    result = run_batch(batch, jobs=1, progress=False)
    assert result.exit_code == 1 and [r.status for r in result.results] == ["ok", "failed"]
    bad = result.results[1]
    assert bad.exit_code == 2 and "half.png" in bad.error and "fracture.map" in bad.error
    assert len(read_video(folder / "out" / "good.mp4")[0]) == FRAMES
    rows, table = read_table(folder / "out")
    assert [(r["run"], r["status"]) for r in rows] == [("good", "ok"), ("bad", "failed")]
    assert "half.png" in table[1]["error"] and table[1]["elements"] is None
    assert (folder / "out" / "contact_sheet.png").is_file()
    text = report(result)
    assert "1 of 2 runs ok" in text and "failed run bad" in text and "half.png" in text


def test_ctrl_c_stops_and_still_writes_the_table(offscreen, folder):
    out = folder / "out"
    # started with SIGINT ignored, as a non-interactive shell starts `shatterbox batch ... &`: the
    # batch and its runs must take the interrupt anyway
    code, stderr, why = interrupted_batch(folder, out, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert code == 130, why
    rows, _ = read_table(out)
    assert [(r["run"], r["status"]) for r in rows] == [(NAMES[0], "interrupted")]
    assert "not started: " + NAMES[1] in stderr
    assert (out / "contact_sheet.png").is_file()


def test_a_batch_run_again_keeps_its_finished_runs_and_records_the_rest(offscreen, folder):
    text = HEAD + '[[runs]]\nname = "good"\nscene = "tiny.toml"\n\n' \
                  '[[runs]]\nname = "bad"\nscene = "tiny.toml"\nmap = "half.png"\n'
    path, out = write_batch(folder, text), folder / "out"
    batch = load_batch(path, out=out)
    half = (folder / "half.png").read_bytes()
    (folder / "half.png").unlink()  # the second run fails, as an interrupted one would stop
    first = run_batch(batch, jobs=1, progress=False)
    assert [r.status for r in first.results] == ["ok", "failed"]
    good = [out / f"good.{ext}" for ext in ("mp4", "json", "log", "final.png")]
    stamps = [p.stat().st_mtime_ns for p in good]
    (folder / "half.png").write_bytes(half)
    second = run_batch(load_batch(path, out=out), jobs=1, progress=False)
    assert second.exit_code == 0 and [r.status for r in second.results] == ["ok", "ok"]
    assert [run.name for run in second.kept] == ["good"]
    assert [p.stat().st_mtime_ns for p in good] == stamps  # kept, not recorded again
    assert len(read_video(out / "bad.mp4")[0]) == FRAMES
    rows, table = read_table(out)
    assert [(r["run"], r["status"]) for r in rows] == [("good", "ok"), ("bad", "ok")]
    assert table[0]["bonds_broken"] == first.rows[0]["bonds_broken"] and table[0]["run_time_s"] > 0
    assert "kept from an earlier batch: good" in report(second)
    # a finished run made with other settings is never replaced silently: nothing runs, exit 2
    changed = write_batch(folder, text.replace(f"frames = {FRAMES}", "frames = 2"))
    with pytest.raises(SceneError, match=r"runs\[0\]: .*good\.mp4 holds a finished recording made by another command"):
        run_batch(load_batch(changed, out=out), jobs=1, progress=False)
    assert [p.stat().st_mtime_ns for p in good] == stamps


def test_sweep_expands_into_named_runs(folder):
    text = HEAD + '[[runs]]\nscene = "tiny.toml"\nmap = "half.png"\nset = {sim = {seed = 3}}\n' \
                  'sweep = {"fracture.n" = [0.001, 30], color_mode = ["material", "level", "fragment"]}\n\n' \
                  '[[runs]]\nname = "plain"\nscene = "tiny.toml"\nframes = 2\nset = ["fracture.p0=2"]\n'
    batch = load_batch(write_batch(folder, text))
    assert batch.name == "pair" and str(batch.out) == "recordings/pair" and batch.columns == 3
    names = [run.name for run in batch.runs]
    assert names[:2] == ["tiny_n=0.001_color_mode=material", "tiny_n=0.001_color_mode=level"]
    assert len(names) == 7 and names[-1] == "plain"
    first = batch.runs[0]
    assert first.params == {"scene": "tiny.toml", "map": "half.png", "sim.seed": 3, "fracture.n": 0.001,
                            "color_mode": "material"}
    argv = first.record_argv()
    assert argv[:2] == ["record", str(folder / "tiny.toml")] and "--map" in argv
    assert argv[argv.index("--color-mode") + 1] == "material" and argv[argv.index("--frames") + 1] == str(FRAMES)
    assert ["--set", "sim.seed=3"] == argv[argv.index("sim.seed=3") - 1:argv.index("sim.seed=3") + 1]
    plain = batch.runs[-1]
    assert plain.setting("frames") == 2 and plain.setting("size") == (W, H) and "--map" not in plain.record_argv()
    assert plain.params == {"scene": "tiny.toml", "frames": 2, "fracture.p0": 2}


RUN = '[[runs]]\nscene = "tiny.toml"\n'
BAD = [
    ('[batch]\nnme = "x"\n' + RUN, "batch.nme"),
    (RUN + 'colour = "red"\n', "runs[0].colour"),
    (RUN + RUN + 'sweep = {"fracture.n" = [1, -1]}\n', "runs[1].sweep.fracture.n"),
    (RUN + 'sweep = {"fracture.n" = 3}\n', "runs[0].sweep.fracture.n"),
    (RUN + 'sweep = {n = [1, 2]}\n', "runs[0].sweep.n"),
    (RUN + 'sweep = {color_mode = ["material", "rainbow"]}\n', "runs[0].sweep.color_mode[1]"),
    ('[[runs]]\nscene = "missing.toml"\n', "runs[0].scene"),
    ('[[runs]]\nname = "x"\n', "runs[0].scene"),
    (RUN + 'map = "missing.png"\n', "runs[0].map"),
    (RUN + 'map = "tiny.toml"\n', "runs[0].map"),  # not an image
    ('[batch]\nsize = "161x120"\n' + RUN, "batch.size"),
    ('[batch]\nformat = "avi"\n' + RUN, "batch.format"),
    ('[batch]\narch = "tpu"\n' + RUN, "batch.arch"),
    (RUN + 'set = {"fracture.nope" = 1}\n', "runs[0].set.fracture.nope"),
    (RUN + 'set = ["fracture.n"]\n', "runs[0].set[0]"),
    (RUN + 'set = ["sim.frames=-3"]\n', "runs[0].set[0]"),
    (RUN + 'set = {frames = 3}\n', "runs[0].set.frames"),
    (RUN + 'frames = 3\nseconds = 1.0\n', "runs[0].seconds"),
    (RUN + 'sweep = {"fracture.n" = [1]}\nset = {"fracture.n" = 2}\n', "runs[0].sweep.fracture.n"),
    (RUN + RUN, "runs[1].name"),  # two runs named 'tiny'
    ('[batch]\nname = "pair"\n', "runs"),
    ('[batch\n', "not valid TOML"),
]


@pytest.mark.parametrize("text, key", BAD, ids=[key for _, key in BAD])
def test_bad_batch_file_names_the_file_and_the_key(folder, text, key):
    path = write_batch(folder, text)
    with pytest.raises(SceneError) as info:
        load_batch(path)
    assert str(path) in str(info.value) and key in str(info.value)


@pytest.mark.parametrize("text, key", [BAD[2], (None, "file not found")])
def test_bad_batch_file_exits_2(folder, text, key):
    path = write_batch(folder, text) if text else folder / "nowhere.toml"
    proc = shatterbox_batch(path, "--out", folder / "out", timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert str(path) in proc.stderr and key in proc.stderr and "Traceback" not in proc.stderr
    assert not (folder / "out").exists()  # nothing ran


# --- the batch keys' metadata: values checked as scene values are, docs generated from it

KEY_CLASSES = (BatchSection, RecordSettings, RunSection)


@pytest.mark.parametrize("text, key, message", [
    # out of range: names the range
    ('[batch]\nfps = -1\n' + RUN, "batch.fps", "-1.0 is out of range: must be > 0.0 Hz"),
    ('[batch]\ncolumns = 0\n' + RUN, "batch.columns", "0 is out of range: must be >= 1"),
    (RUN + 'seconds = 0\n', "runs[0].seconds", "0.0 is out of range: must be > 0.0 s"),
    (RUN + 'sweep = {frames = [3, -1]}\n', "runs[0].sweep.frames[1]", "-1 is out of range: must be >= 0"),
    ('[batch]\nprecision = "f16"\n' + RUN, "batch.precision", "'f16' is not one of 'f32', 'f64'"),
    # of the wrong type: names the type
    ('[batch]\nframes = "ten"\n' + RUN, "batch.frames", "expected a whole number, got 'ten'"),
    ('[batch]\nframes = 2.5\n' + RUN, "batch.frames", "expected a whole number, got 2.5"),
    ('[batch]\nfps = true\n' + RUN, "batch.fps", "expected a number, got True"),
    ('[batch]\nout = 3\n' + RUN, "batch.out", "expected a string, got 3"),
    (RUN + 'name = ""\n', "runs[0].name", "expected a non-empty string"),
    ('[batch]\nsize = 320\n' + RUN, "batch.size", 'expected "WIDTHxHEIGHT" or [width, height], got 320'),
])
def test_bad_value_names_the_file_the_key_and_what_is_allowed(folder, text, key, message):
    path = write_batch(folder, text)
    with pytest.raises(SceneError) as info:
        load_batch(path)
    assert str(info.value) == f"{path}: {key}: {message}" and info.value.key == key


@pytest.mark.parametrize("cls", KEY_CLASSES)
def test_every_batch_key_has_unit_doc_and_range_metadata(cls):
    for f in dataclasses.fields(cls):
        meta = f.metadata
        assert isinstance(meta["unit"], str) and meta["doc"].strip(), f"{cls.__name__}.{f.name}"
        assert {"lo", "hi", "lo_open", "choices", "kind", "default_doc"} <= set(meta), f"{cls.__name__}.{f.name}"
        assert f.default is None  # not given: record's (or the batch's) own default


def test_settings_that_become_scene_keys_take_their_range():
    fps, arch = (f for f in dataclasses.fields(RecordSettings) if f.name in ("fps", "arch"))
    for setting, scene_key in ((fps, "frame_rate_hz"), (arch, "arch")):
        scene_meta = {f.name: f for f in dataclasses.fields(SimSpec)}[scene_key].metadata
        assert all(setting.metadata[k] == scene_meta[k] for k in ("unit", "lo", "hi", "lo_open", "choices"))


def test_unknown_key_message_lists_the_documented_keys(folder):
    with pytest.raises(SceneError) as info:
        load_batch(write_batch(folder, RUN + 'colour = "red"\n'))
    listed = str(info.value).split("allowed: ")[1].split(", ")
    assert sorted(listed) == sorted(f.name for cls in (RunSection, RecordSettings) for f in dataclasses.fields(cls))


def test_docs_key_tables_are_generated_from_the_metadata():
    text = batch_docs.DOC.read_text(encoding="utf-8")
    assert text.count("<!-- keys ") == len(batch_docs.TABLES)
    assert text == batch_docs.update(text), "docs/batch.md is stale: python -m app.commands.batch.docs"
    for cls in KEY_CLASSES:
        assert all(f"| `{f.name}` |" in text for f in dataclasses.fields(cls))
