"""What a finished batch writes and prints: `summary.csv` and `summary.json` (one row per run started:
`TABLE_COLUMNS` around the run's parameters; each written whole, so an interrupted write leaves the
previous table), `contact_sheet.png`, and the closing report text."""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Optional

from sim.measure.io import write_atomically

from app.commands.batch.spec import PATH_KEYS, display, toml_value

# the table: run, status, the runs' parameters, then these summary keys
TABLE_COLUMNS = ("elements", "bonds", "bonds_broken", "fragment_count", "largest_fragment",
                 "largest_fragment_fraction", "shape_iou", "levels", "strategy", "video_frames", "sim_time_s",
                 "wall_time_s", "build_time_s", "render_time_per_frame_s")
# the columns the simulation decides: equal for the same batch whichever executor ran it (no times, no paths)
PHYSICS_COLUMNS = ("run", "status", "exit_code", "elements", "bonds", "bonds_broken", "fragment_count",
                   "largest_fragment", "largest_fragment_fraction", "shape_iou", "levels", "strategy", "video_frames",
                   "sim_time_s")


def table_rows(result) -> list[dict]:
    """One row per run started: run, status, exit code, error, its parameters, summary keys, files."""
    param_names = list(dict.fromkeys(name for r in result.results for name in r.run.params))
    rows = []
    for r in result.results:
        s = r.summary or {}
        fragments = s.get("fragments") or [None]
        row = {"run": r.run.name, "status": r.status, "exit_code": r.exit_code, "error": r.error}
        row.update({name: r.run.params.get(name) for name in param_names})
        row.update({name: _finite(s.get(name)) for name in TABLE_COLUMNS})
        row["largest_fragment"] = fragments[0]
        row["run_time_s"] = round(r.wall_s, 3)  # the whole process: start-up, build, simulation, video
        row.update(video=str(r.run.video), summary=str(r.run.summary) if r.summary is not None else None,
                   final_frame=str(r.run.final_frame) if r.run.final_frame.is_file() else None, log=str(r.run.log))
        rows.append(row)
    return rows


def _finite(value):
    """NaN and infinities (a fit with too few fragments) become None: JSON has no NaN."""
    return None if isinstance(value, float) and not math.isfinite(value) else value


def write_outputs(result):
    """summary.csv, summary.json and contact_sheet.png in the batch's out folder (a BatchResult's)."""
    out = result.batch.out
    result.rows = table_rows(result)
    text = json.dumps(result.rows, indent=2, allow_nan=False, default=str) + "\n"
    result.table_json = write_atomically(out / "summary.json", lambda f: f.write(text.encode("utf-8")))
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=list(result.rows[0]) if result.rows else ["run", "status"])
    writer.writeheader()
    writer.writerows({k: _csv_value(v) for k, v in row.items()} for row in result.rows)
    result.table_csv = write_atomically(out / "summary.csv", lambda f: f.write(table.getvalue().encode("utf-8")))
    result.contact_sheet = _write_contact_sheet(result, out / "contact_sheet.png")


def _csv_value(value):
    if value is None:
        return ""
    if isinstance(value, (list, dict, bool)):
        return toml_value(value)
    return value


def _write_contact_sheet(result, path: Path) -> Path:
    from app.render.contact_sheet import Cell, save_contact_sheet

    runs = [r.run for r in result.results]
    varying = [name for name in dict.fromkeys(n for run in runs for n in run.params)
               if len({display(run.params.get(name)) for run in runs}) > 1]
    shared = [_label(n, v) for n, v in (runs[0].params.items() if runs else []) if n not in varying]
    cells = []
    for r in result.results:
        label = [_label(n, r.run.params.get(n)) for n in varying] or [r.run.name]
        failed = r.status != "ok"
        detail = f"{r.status.upper()}: {r.error.splitlines()[-1]}" if failed and r.error else _results_line(r.summary)
        cells.append(Cell(image=r.run.final_frame if r.run.final_frame.is_file() else None, label=label,
                          detail=detail, failed=failed, lines=[r.status.upper(), *r.error.splitlines()]))
    ok, total = sum(r.status == "ok" for r in result.results), len(result.batch.runs)
    title = f"{result.batch.name}: {total} runs" if ok == total else f"{result.batch.name}: {ok} of {total} runs ok"
    return save_contact_sheet(path, cells, result.batch.columns, title, "   ".join(shared))


def _label(name: str, value) -> str:
    """'star' for a scene or map, 'n = 0.001' for a setting or scene key."""
    if name in PATH_KEYS:
        return Path(str(value)).stem if value is not None else f"no {name}"
    return f"{name.split('.')[-1]} = {'-' if value is None else display(value)}"


def _results_line(summary: Optional[dict]) -> str:
    if not summary:
        return ""
    parts = []
    if summary.get("shape_iou") is not None:
        parts.append(f"IoU {summary['shape_iou']:.2f}")
    parts.append(f"{summary.get('fragment_count', len(summary.get('fragments', [])))} fragments")
    if summary.get("bonds"):
        parts.append(f"{100.0 * summary['bonds_broken'] / summary['bonds']:.0f}% bonds broken")
    return "   ".join(parts)


def report(result) -> str:
    """The text printed at the end of `shatterbox batch`: counts, outputs, failed runs and their log tails."""
    b = result.batch
    ok = sum(r.status == "ok" for r in result.results)
    lines = [f"shatterbox: batch {b.name}: {ok} of {len(b.runs)} runs ok in {result.wall_s:.1f} s; wrote "
             f"{result.table_csv}, {result.table_json.name} and {result.contact_sheet.name}"]
    for r in result.results:
        if r.status != "ok":
            lines.append(f"  {r.status} run {r.run.name} (exit code {r.exit_code}, log {r.run.log}):")
            lines += [f"    | {line}" for line in r.error.splitlines()]
    if result.kept:
        lines.append(f"  kept from an earlier batch: {', '.join(run.name for run in result.kept)}")
    if result.not_started:
        lines.append(f"  not started: {', '.join(run.name for run in result.not_started)}")
    return "\n".join(lines)
