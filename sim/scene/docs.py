"""Generates the key reference of docs/scenes.md from the scene dataclasses' metadata.

    python -m sim.scene.docs > docs/scenes.md      (tests check the file is up to date)
"""
from __future__ import annotations

import dataclasses

from sim.scene.spec import SECTIONS, Shot

INTRO = """# Scene files

A scene is a TOML file; `shatterbox run SCENE.toml` simulates it. Every key is optional and has the
default shown; unknown sections or keys and out-of-range values are rejected with a message naming
the file and the key (exit code 2). SI units throughout. Any key can be overridden on the command line
with `--set section.key=value` (TOML syntax for the value: `--set sim.frames=30`,
`--set shots[0].velocity_m_s=[0,0,-20]`, `--set sim.arch=vulkan`).

Beyond each key's range: every number must be 0 or between 1e-30 and 1e30 in magnitude (the
simulation runs in 32-bit floats, where anything outside that overflows or vanishes); a ball must
start outside the wall's box (or every explicit element) and apart from every ball launched at the
same time; explicit elements must be at distinct positions; a manual camera must look at a point
other than its own position, with an `up` that is not along the view.

The method these keys parametrise (the paper's equations and where Shatterbox departs from it) is
[method.md](method.md). The same scene can be built in Python:

```python
from sim import Scene, WallSpec, Shot, Simulation
scene = Scene(wall=WallSpec(elements=1024), shots=[Shot(time_s=0.1, position_m=(0, 0.5, 0.3))])
sim = Simulation.from_scene(scene, arch="cpu")
for _ in range(30):
    sim.step_frame()
print(sim.summary()["fragments"][:5])
```

## Coordinates and the wall's support

y is up; the floor is the plane `y = floor.height_m`; the wall's front face looks towards +z, where
the camera and the balls come from. The wall box spans `base_center_m ± size/2` in x and z and
`size_m[1]` upwards in y. Element *centres* are packed inside the box (as in the paper, a sphere may
stick out of a face by up to r; its Voronoi cell is clipped to the box), with the bottom raised by r
so nothing starts pressed into the floor.

The wall stands on the floor and is tied to it: every element whose centre lies within
`wall.anchor_height_m` of the bottom is held at its initial point by a breakable zero-length gap
spring (stiffness `material.bond_stiffness_n_m`), the wall's foundation. An anchor breaks when its
element moves more than `bond_break_strain x (2r + skin) x anchor_strength x p` away from where it
stood at t = 0 (the settled wall), p being 1 except under a map with the shape grouping, where the
foundation follows the map: p0 under the shape, pH under the brittle region (whose pieces then
fall away freely). Set `anchor_height_m = 0` for a free-standing wall (a 1 m tall, 8 cm deep wall
of these soft bonds then slowly topples).

## Bonds

Without `bonds.pairs`, every edge of the 3-D Delaunay tetrahedralisation of the element centres
becomes a gap spring, except edges longer than `bonds.max_length_factor x 2r`: those span a gap
wide enough for another element and are almost all hull slivers lying along the wall's faces. A
bond's spring joins two attachment points fixed in the two elements' body frames, both at the bond
midpoint at rest, so it restores length and direction; a torsional spring restores twist. A bond
breaks for good when the change of its strain `(l - l0) / l0`, its bend angle (between its t = 0
direction and its current one, in either element's body frame) or the change of its twist angle (about
the bond axis) exceeds the material threshold times the bond's strength coefficient `p_i` (checked
in that order; the summary's `broken_by` counts which). All three are measured from the wall at
t = 0, settled under its own weight (`wall.settle_s`), so a bond breaks on what a hit adds to the
load it already carries. Force laws and breaking: [method.md](method.md) §3-§5.

## Explicit elements

Instead of `[wall]`, `[elements]` lists element positions (and optionally velocities and angular
velocities); `[bonds] pairs = [[0, 1], ...]` then lists the gap springs. This is how the analytic
test scenes in `tests/scenes/` (two bonded elements, two colliding spheres, a falling sphere) are
written.

## Time step

By default (`sim.dt_s = 0`) the time step is automatic: `sim.dt_bound_fraction` (1.0) of the
stability bound of the wall as built, so a wall of smaller elements or stiffer mortar gets a
smaller step without anyone asking. The bound (`sim/build/stability.py`) is `2 / omega_max` of the
bonded network's highest mode (lever arms and twist included, by Lanczos iteration), plus every
element pressed by 12 neighbours, a ball and the floor at once, lowered for the dashpots and the
local damping; the summary reports it as `stable_dt_estimate_s`, next to the `dt` used.
A given `sim.dt_s` is rounded down so that one frame (`1 / sim.frame_rate_hz`) is a whole number
of steps. A dt above the bound is refused: making the `Simulation` raises a SceneError naming
`sim.dt_s` and the bound (`shatterbox run` exits with code 2), unless `sim.allow_unstable_dt =
true`, which runs it anyway (for stability benchmarks; a run that blows up is then stopped by the
per-frame health check).

## Keys
"""


def _default(f):
    value = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        return "[" + ", ".join(map(str, value)) + "]" if value else "[]"
    return repr(value)


def _range(meta):
    parts = []
    if meta.get("choices"):
        parts.append(" / ".join(f"`{c}`" for c in meta["choices"]))
    if meta.get("lo") is not None:
        parts.append(f"{'>' if meta.get('lo_open') else '>='} {meta['lo']}")
    if meta.get("hi") is not None:
        parts.append(f"<= {meta['hi']}")
    return ", ".join(parts)


def render_markdown() -> str:
    lines = [INTRO]
    tables = list(SECTIONS.items()) + [("[shots]", Shot)]
    for name, cls in tables:
        title = f"[[shots]] (a list: one table per ball, fired in order)" if name == "[shots]" else f"[{name}]"
        lines.append(f"### {title}\n\n{cls.__doc__.strip()}\n")
        lines.append("| key | default | unit | allowed | meaning |\n|---|---|---|---|---|")
        for f in dataclasses.fields(cls):
            m = f.metadata
            lines.append(f"| `{f.name}` | `{_default(f)}` | {m.get('unit') or ''} | {_range(m)} | {m.get('doc', '')} |")
        lines.append("")
    lines.append("Top level: `name` (string, default: the file name) names the scene in summaries.\n")
    return "\n".join(lines)


if __name__ == "__main__":
    print(render_markdown(), end="")
