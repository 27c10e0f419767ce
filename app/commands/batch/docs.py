"""Generates the key tables of docs/batch.md from the batch keys' metadata (spec.py), as
sim/scene/docs.py generates docs/scenes.md; the prose around the tables is the file's own.

    python -m app.commands.batch.docs            rewrite the tables in docs/batch.md
    python -m app.commands.batch.docs --check    exit 1 when they are stale (tests check this too)

A table sits between `<!-- keys NAME -->` and `<!-- /keys -->`, NAME one of TABLES.
"""
from __future__ import annotations

import dataclasses
import re
import sys
from pathlib import Path

from sim.scene.docs import _range as scene_range

from app.commands.batch.spec import BatchSection, RecordSettings, RunSection

DOC = Path(__file__).resolve().parents[3] / "docs" / "batch.md"
TABLES = {"batch": BatchSection, "record": RecordSettings, "runs": RunSection}
# the record settings' row under the tables of the sections that take them
SETTINGS_ROW = {"batch": "defaults of every run (see below)", "runs": "for this table's runs"}
KINDS = {int: "integer", float: "number", str: "string"}
BLOCK = re.compile(r"(<!-- keys (\w+) -->\n)(.*?)(<!-- /keys -->)", re.S)


def render_table(name: str) -> str:
    lines = ["| key | type | unit | allowed | default | meaning |", "|---|---|---|---|---|---|"]
    for f in dataclasses.fields(TABLES[name]):
        m = f.metadata
        meaning = f"`{m['flag']}`: {m['doc']}" if m["flag"] else m["doc"]
        lines.append(f"| `{f.name}` | {m['type_doc'] or KINDS[m['kind']]} | {m['unit']} | "
                     f"{m['allowed_doc'] or scene_range(m)} | {m['default_doc']} | {meaning} |")
    if name in SETTINGS_ROW:
        lines.append(f"| record settings | | | | | {SETTINGS_ROW[name]} |")
    return "\n".join(lines) + "\n"


def update(text: str) -> str:
    """docs/batch.md's text with every key table regenerated."""
    return BLOCK.sub(lambda m: m[1] + render_table(m[2]) + m[4], text)


def main(argv: list[str]) -> int:
    text = DOC.read_text(encoding="utf-8")
    if "--check" in argv:
        stale = update(text) != text
        if stale:
            print(f"{DOC} is stale: python -m app.commands.batch.docs", file=sys.stderr)
        return int(stale)
    DOC.write_text(update(text), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
