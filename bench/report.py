"""Re-make the tables of BENCHMARKS.md from bench/results/*.json.

    python bench/report.py [--check] [--results DIR] [--doc PATH]

Only the text between a section's marker comments is rewritten; everything outside them is left
byte for byte as it is:

    <!-- bench:NAME -->
    (generated: a line naming the machine and date, then the table)
    <!-- /bench:NAME -->

Sections (NAME: source file in --results):
    stability         stability.json       largest stable dt against the engine's bound
    stability-stress  stability.json       the stress cases on the same wall
    throughput        throughput.json      step time against wall size
    skipping          skipping.json        each optimisation switched off in turn
    work_precision    work_precision.json  run time against error (the script's own markdown table)

A section whose JSON does not exist is left as it is. A section whose marker pair is missing (or
appears twice) gets a warning and is not written; no text is added outside markers. The date is the
JSON's "date" key if it has one, else the date of the last commit of the file when it is committed
and unmodified (so that --check gives the same answer in any checkout), else the file's mtime (UTC).

Exit status: 0; with --check, 1 if the document would change (nothing is written); otherwise 2 if a
JSON file could not be read or rendered (that section is left as it is).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
DOC = ROOT / "BENCHMARKS.md"


def _k_default() -> float:
    """bench/stability.py's K_DEFAULT (N/m; its JSON has only the factors), read from the source so
    that this script does not import Taichi."""
    try:
        m = re.search(r"^K_DEFAULT\s*=\s*([0-9.eE+_-]+)", (ROOT / "bench" / "stability.py").read_text(), re.M)
        return float(m.group(1).replace("_", "")) if m else 1.0e6
    except (OSError, ValueError):
        return 1.0e6


# --- formatting ----------------------------------------------------------------------------------
def cell(x) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def table(head: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _us(s) -> str:
    return "-" if s is None else f"{1e6 * s:.1f} us"


def header_line(data: dict, source: str, date: str) -> str:
    quick = " A --quick smoke run: its numbers only show that the script works." if data.get("quick") else ""
    return (f"Machine: {data.get('machine', 'not recorded')}; date: {date} (`{source}`, written into this "
            f"block by `python bench/report.py`).{quick}")


# --- sections: data dict -> markdown table ---------------------------------------------------------
def render_stability(data: dict) -> str:
    k0 = _k_default()
    rows = []
    for r in data["dt"]:
        f = r["stiffness_factor"]
        best = r["largest_stable_s"]
        rows.append([f"x {f:g} ({k0 * f:.2g} N/m)", _us(r["bound_s"]),
                     _us(best) if best is not None else "unstable at the bound",
                     f"{r['ratio']:.2f}" if r.get("ratio") is not None else "-"])
    return table(["bond and contact stiffness", "bound", "largest stable", "ratio"], rows)


def render_stability_stress(data: dict) -> str:
    rows = [[r["case"], r["status"], f"{r['max_speed_m_s']:.1f} m/s", f"{r['speed_limit_m_s']:.0f} m/s",
             f"{r['bonds_broken']} / {r['bonds']}"] for r in data["stress"]]
    return table(["case", "status", "fastest element", "speed limit", "bonds broken"], rows)


def render_throughput(data: dict) -> str:
    rows = [[f"{r['elements']:,}", f"{r['bonds']:,}", f"{1e3 * r['step_s']:.2f} ms",
             f"{r['element_steps_per_s']:,.0f}", f"{r['real_time_factor']:.4f}", f"{r['build_s']:.1f} s"]
            for r in data["walls"]]
    out = table(["elements", "bonds", "per step", "element-steps / s", "x real time", "build"], rows)
    peer = data.get("lammps_peer")
    if peer:  # bench/peer.py, side by side
        prow = [[r["code"], f"{r['steps']:,}", f"{r['stepping_s']:.2f} s", f"{r['particle_steps_per_s']:.3g}",
                 "-" if r.get("x_lammps") is None else f"{r['x_lammps']:.2f}"] for r in peer["rows"]]
        out += ("\n\nThe LAMMPS peer scene (2048 spheres + the ball, 6341 bonds, dt = 5e-6 s), best of "
                f"{peer['repeats']} each, side by side:\n\n"
                + table(["code", "steps", "stepping", "particle-steps / s", "x LAMMPS"], prow))
    return out


def render_skipping(data: dict) -> str:
    rows = []
    for sc in data["scenes"]:
        label = (f"{sc['name']} ({sc['elements']:,} elements, {sc['bonds']:,} bonds, "
                 f"{sc['simulated_s']:.3g} s simulated)")
        for i, r in enumerate(sc["rows"]):
            rtf = r.get("real_time_factor")
            rows.append([label if i == 0 else "", r["variant"], f"{1e3 * r['step_s']:.3f} ms",
                         f"{r['speedup_vs_nothing_skipped']:.2f} x", r["grid_builds"],
                         f"{r['mean_awake_fraction']:.2f}", f"{r['bonds_broken_fraction']:.4f}",
                         f"{r['largest_fragment_fraction']:.3f}", "-" if rtf is None else f"{rtf:.4f}"])
    return table(["scene", "variant", "per step", "speed-up over nothing skipped", "grid builds",
                  "mean awake fraction", "bonds broken", "largest fragment", "x real time"], rows)


def _wp_table_from_rows(rows: list[dict]) -> str:
    """Only for a JSON without "markdown_table": the settings' wall times and raw errors."""
    measures = list(rows[0]["errors"]) if rows else []
    out = []
    for r in rows:
        errs = [("-" if r["errors"][m] is None else f"{r['errors'][m]:.3g}") for m in measures]
        out.append([r["setting"] + (" (default)" if r.get("default") else ""), r["steps_per_frame"],
                    f"{r['elastic']['wall_s']:.1f}", f"{r['fracture']['wall_s']:.1f}", *errs])
    return table(["setting", "steps/frame", "elastic wall s", "fracture wall s", *measures], out)


def render_work_precision(data: dict) -> str:
    text = data.get("markdown_table") or _wp_table_from_rows(data["rows"])
    parts = [text.strip("\n")]
    if data.get("markdown_table"):
        parts.append("Bold: on that measure's Pareto front (no setting both faster and more accurate).")
    if data.get("recommendation"):
        parts.append(f"Recommendation: {data['recommendation']}")
    return "\n\n".join(parts)


SECTIONS = {  # marker name: (JSON file in --results, renderer)
    "stability": ("stability.json", render_stability),
    "stability-stress": ("stability.json", render_stability_stress),
    "throughput": ("throughput.json", render_throughput),
    "skipping": ("skipping.json", render_skipping),
    "work_precision": ("work_precision.json", render_work_precision),
}


def render_section(name: str, data: dict, source: str, date: str) -> str:
    """The whole generated block of one section: the machine-and-date line, a blank line, the table."""
    return header_line(data, source, date) + "\n\n" + SECTIONS[name][1](data)


# --- dates ---------------------------------------------------------------------------------------
def results_date(path: Path, data: dict) -> str:
    if data.get("date"):
        return str(data["date"])
    try:
        clean = subprocess.run(["git", "status", "--porcelain", "--", path.name], cwd=path.parent,
                               capture_output=True, text=True, timeout=10)
        if clean.returncode == 0 and not clean.stdout.strip():
            log = subprocess.run(["git", "log", "-1", "--format=%cs", "--", path.name], cwd=path.parent,
                                 capture_output=True, text=True, timeout=10)
            if log.returncode == 0 and log.stdout.strip():
                return log.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return _dt.datetime.fromtimestamp(path.stat().st_mtime, tz=_dt.timezone.utc).date().isoformat()


# --- markers -------------------------------------------------------------------------------------
def markers(name: str) -> tuple[str, str]:
    return f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"


def find_block(text: str, name: str):
    """(start, end) of the text between the section's markers, or a reason it cannot be used."""
    op, cl = markers(name)
    n_op, n_cl = text.count(op), text.count(cl)
    if n_op == 0 and n_cl == 0:
        return f"no `{op}` ... `{cl}` marker pair"
    if n_op != 1 or n_cl != 1:
        return f"`{op}` appears {n_op} times and `{cl}` {n_cl} times (want once each)"
    start, end = text.index(op) + len(op), text.index(cl)
    if end < start:
        return f"`{cl}` comes before `{op}`"
    return start, end


def replace_blocks(text: str, blocks: dict[str, str]) -> tuple[str, list[str]]:
    """Put each block between its markers; returns the new text and one warning per section whose
    markers are missing or broken (those are left alone). Outside the markers nothing changes."""
    nl = "\r\n" if "\r\n" in text else "\n"
    warnings = []
    for name, body in blocks.items():
        where = find_block(text, name)
        if isinstance(where, str):
            warnings.append(f"section {name}: {where}; not written")
            continue
        start, end = where
        inner = nl + body.strip("\n").replace("\n", nl) + nl + nl
        text = text[:start] + inner + text[end:]
    return text, warnings


# --- main ----------------------------------------------------------------------------------------
def _shown(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def build_blocks(results: Path) -> tuple[dict[str, str], list[str], list[str]]:
    """(blocks by section, notes, errors) from the JSON files in `results`."""
    blocks, notes, errors, loaded = {}, [], [], {}
    for name, (fname, _) in SECTIONS.items():
        path = results / fname
        if fname not in loaded:
            if not path.exists():
                loaded[fname] = None
                notes.append(f"{_shown(path)} not found: its sections are left as they are")
            else:
                try:
                    loaded[fname] = json.loads(path.read_text())
                except (OSError, ValueError) as exc:
                    loaded[fname] = None
                    errors.append(f"{_shown(path)}: cannot read it ({exc})")
        data = loaded[fname]
        if data is None:
            continue
        try:
            blocks[name] = render_section(name, data, _shown(path), results_date(path, data))
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            errors.append(f"section {name}: cannot render {_shown(path)} ({type(exc).__name__}: {exc}); left as it is")
    return blocks, notes, errors


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="\n\n".join(__doc__.split("\n\n")[1:]),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true",
                    help="write nothing; exit 1 if the document would change, 0 if it is up to date")
    ap.add_argument("--results", type=Path, default=RESULTS, help="folder of the JSON files (default bench/results)")
    ap.add_argument("--doc", type=Path, default=DOC, help="the markdown file to update (default BENCHMARKS.md)")
    args = ap.parse_args(argv)

    blocks, notes, errors = build_blocks(args.results)
    raw = args.doc.read_bytes()
    old = raw.decode("utf-8")
    new, warnings = replace_blocks(old, blocks)
    for line in notes:
        print(f"note: {line}", file=sys.stderr)
    for line in warnings:
        print(f"warning: {line}", file=sys.stderr)
    for line in errors:
        print(f"error: {line}", file=sys.stderr)
    # sections with JSON but no markers were warned about above; also warn for markers-less sections
    # whose JSON is missing, so that a removed marker does not go unnoticed
    for name in SECTIONS:
        if name not in blocks and isinstance(find_block(old, name), str):
            print(f"warning: section {name}: {find_block(old, name)} in {_shown(args.doc)}", file=sys.stderr)
    changed = new != old
    written = [n for n in blocks if not isinstance(find_block(old, n), str)]
    if args.check:
        print(f"{_shown(args.doc)} {'would change' if changed else 'is up to date'} "
              f"(sections checked: {', '.join(written) or 'none'})")
        return 1 if changed else (2 if errors else 0)
    if changed:
        args.doc.write_bytes(new.encode("utf-8"))
    print(f"{_shown(args.doc)}: {'updated' if changed else 'unchanged'} "
          f"(sections written: {', '.join(written) or 'none'})")
    return 2 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
