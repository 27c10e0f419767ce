"""Work-precision: run time against error for the time step (= substeps per frame), f32 against f64
and velocity Verlet against symplectic Euler. Writes bench/results/work_precision.json and
docs/img/work_precision.png, and prints a markdown table for BENCHMARKS.md.

    python bench/work_precision.py [--quick] [--seconds 0.35] [--elastic-seconds 0.5] [--seeds 5]
                                   [--ref-divisor 4] [--out PATH.json]

Every setting (dt x precision x integrator) runs two scenes on arch cpu; each is compared with a
reference run of the same scene: f64, velocity Verlet, dt = the default (automatic) step / ref-divisor.

elastic   tests/scenes/tiny_wall.toml (120 elements) hit by a slow 2 m/s ball, with breaking off
          (break thresholds 1e9) and every dashpot at 0, so the total energy is conserved. Errors:
          the RMS element position error against the reference, over all elements and every frame,
          in element radii; and the energy drift max_t |E(t) - E(0)| / (the ball's kinetic energy),
          E(0) including the ball about to be launched.
fracture  scenes/default.toml (the paper's 2048-element wall), shortened to --seconds (0.35 s: the
          first shot only; the second comes at 0.45 s), debris off (visual only), with the half map
          maps/upper_half_brittle.png added only to measure a shape IoU (the strategy stays uniform,
          so the strengths do not change). Trajectories are chaotic here, so the errors are
          differences of outcomes: fraction of bonds broken, largest-fragment mass fraction, shape
          IoU, and the size distribution of the debris (KS distance of the mass-weighted fragment
          size CDFs, the largest fragment left out).
          The reference is also run at --seeds packing seeds, and once more at seed 1 with its ball
          1e-6 faster (PERTURBATION): a setting is "within noise" on a measure when its difference
          from the seed-1 reference is no larger than the noise, the larger of the seed spread (the
          largest difference between the seed-1 reference and another seed's) and the perturbed
          spread (the perturbed run's difference from it), so chaos alone is never counted as an
          error. Measured on 2026-12-17: the perturbed run broke the very same bonds (spread 0), and
          the three packings broke 764, 757 and 762 of ~12,200 bonds, while the settings differ by
          7-48: their differences are the integration's (the f64 run at half the default step
          differs by as much as the default).

Time steps swept: 0.5, 1.0 (the automatic default) and 1.25 x the fracture wall's stability
bound (above it the engine needs sim.allow_unstable_dt; the largest stable step measured is
1.2-1.4x the bound, see BENCHMARKS.md). Wall time is stepping only (`Simulation.wall_time_s`: no
build, no settling), with the first frame of an unsettled scene (JIT compilation) replaced by the
median frame. A run that blows up (Simulation.check_health, every frame) is kept in the table as
diverged.

The full run prints its own estimate first: 12 settings x 2 scenes plus 4 reference runs, the
three f64 references at dt / 4 on the 2048-element wall being most of the stepping. --quick (a 330-element wall, 2
settings, about 35 s) only checks that the script works; it writes to a temporary folder unless
--out is given. The settling time of each run is in the JSON (settle_wall_s), not in the plot.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.results_io import figure, machine, save_figure, save_results  # noqa: E402

ELASTIC_SCENE = ROOT / "tests" / "scenes" / "tiny_wall.toml"
FRACTURE_SCENE = ROOT / "scenes" / "default.toml"
PLOT = ROOT / "docs" / "img" / "work_precision.png"

# x the fracture wall's stable_dt_estimate: 1.0 is the automatic default (sim.dt_s = 0), 1.25 needs
# sim.allow_unstable_dt (the largest stable step measured is 1.2-1.4 x the bound, see BENCHMARKS.md)
BOUND_FACTORS = (0.5, 1.0, 1.25)
DEFAULT_FACTOR = 1.0
POSITION_TOLERANCE_R = 0.01      # the recommendation's elastic threshold: 1 % of an element radius

ELASTIC_OVERRIDES = [
    # nothing breaks (the anchors' threshold is bond_break_strain x 2r x anchor_strength, so it goes too)
    "material.bond_break_strain=1e9", "material.bond_break_bend_rad=1e9", "material.bond_break_twist_rad=1e9",
    # no dashpot anywhere: tangential contact forces are dashpots capped by friction, so they vanish as well
    "material.bond_damping_n_s_m=0.0", "material.contact_damping_normal_n_s_m=0.0",
    "material.contact_damping_tangential_n_s_m=0.0", "floor.damping_normal_n_s_m=0.0",
    "floor.damping_tangential_n_s_m=0.0",
    # slow enough that the unbreakable wall stays a small-strain elastic problem (15 m/s would push
    # the ball ~4 cm into an element)
    "shots[0].velocity_m_s=[0.0, 0.0, -2.0]",
]
# the map path is taken from the scene file's folder (scenes/)
FRACTURE_OVERRIDES = ["debris.enabled=false", 'fracture.map="../maps/upper_half_brittle.png"']
# --quick: a 330-element wall at the paper's packing density, hit in its middle, settled for less
# (building and settling a simulation, not stepping it, is most of a quick run's time)
QUICK_FRACTURE_OVERRIDES = ["wall.size_m=[0.4, 0.4, 0.08]", "wall.elements=330", "wall.settle_s=0.01",
                            "shots[0].position_m=[0.0, 0.25, 0.3]"]
ELEMENT_STEPS_PER_S = 7e5  # for the up-front time estimate: BENCHMARKS.md's rate on the 2-core machine

ELASTIC_MEASURES = {"rms_position_error_r": "RMS position error (element radii)",
                    "energy_drift": "energy drift (/ ball kinetic energy)"}
FRACTURE_MEASURES = {"bonds_broken_fraction": "Δ fraction of bonds broken",
                     "largest_fragment_fraction": "Δ largest-fragment mass fraction",
                     "shape_iou": "Δ shape IoU",
                     "fragment_size_ks": "debris size distribution (KS distance)"}


# --- pure numpy helpers (tests/test_work_precision.py) --------------------------------------------
def pareto_front(times, errors) -> np.ndarray:
    """Mask of the points no other point dominates: none at most as slow *and* at most as wrong,
    and better in one. Non-finite points (diverged runs) are never on the front."""
    t, e = np.asarray(times, dtype=float), np.asarray(errors, dtype=float)
    ok = np.isfinite(t) & np.isfinite(e)
    front = ok.copy()
    for i in np.flatnonzero(ok):
        dominated = ok & (t <= t[i]) & (e <= e[i]) & ((t < t[i]) | (e < e[i]))
        front[i] = not dominated.any()
    return front


def rms_position_error(pos, pos_ref, radius: float) -> float:
    """sqrt(mean over frames and elements of |x - x_ref|^2) / radius; pos and pos_ref are (F, N, 3)."""
    pos, pos_ref = np.asarray(pos, dtype=np.float64), np.asarray(pos_ref, dtype=np.float64)
    if pos.shape != pos_ref.shape:
        raise ValueError(f"shapes differ: {pos.shape} against {pos_ref.shape}")
    return float(np.sqrt(np.mean(np.sum((pos - pos_ref) ** 2, axis=-1))) / radius)


def energy_drift(energy, e0: float, scale: float) -> float:
    """max_t |E(t) - E(0)| / scale."""
    return float(np.max(np.abs(np.asarray(energy, dtype=np.float64) - e0)) / scale)


def mass_weighted_cdf(masses, at) -> np.ndarray:
    """Fraction of the total mass in fragments of mass <= each value of `at`."""
    m = np.sort(np.asarray(masses, dtype=np.float64))
    cum = np.concatenate([[0.0], np.cumsum(m)]) / m.sum()
    return cum[np.searchsorted(m, np.asarray(at, dtype=np.float64), side="right")]


def fragment_size_ks(masses_a, masses_b, exclude_largest: bool = True) -> float:
    """Kolmogorov-Smirnov distance between two fragment size distributions, each the mass fraction in
    fragments up to a size (the Rosin-Rammler passing curve of sim/measure/metrics.py). A fragment's size
    (6 V / pi)^(1/3) grows with its mass, so the CDFs are evaluated on masses directly.

    The largest fragment (what is left of the wall) is left out, as the Rosin-Rammler fit leaves it
    out: with it, the CDF jumps by its whole mass fraction at its size, and the distance measures
    only whether the two largest fragments weigh the same (largest_fragment_fraction says that).
    What remains is the debris distribution; with no debris on one side the distance is 1 (0 on both)."""
    a, b = (np.sort(np.asarray(x, dtype=np.float64))[::-1] for x in (masses_a, masses_b))
    if exclude_largest:
        a, b = a[1:], b[1:]
    if len(a) == 0 or len(b) == 0:
        return 0.0 if len(a) == len(b) else 1.0
    at = np.union1d(a, b)
    return float(np.max(np.abs(mass_weighted_cdf(a, at) - mass_weighted_cdf(b, at))))


def seed_spread(reference, others, distance=None) -> float:
    """The noise yardstick: the largest distance between the reference's outcome and the same
    reference run at another seed (default distance |a - b|); nan without other seeds."""
    distance = distance or (lambda a, b: abs(float(a) - float(b)))
    values = [distance(reference, o) for o in others]
    return float(max(values)) if values else float("nan")


# the perturbed reference's ball is this much faster (relative): no physical difference, far
# above f64 rounding, so its outcome shows how far chaos alone moves the reference's
PERTURBATION = 1e-6


def perturbed_shot(scene) -> list:
    """The --set override that makes the scene's first ball PERTURBATION faster."""
    v = [float(c) * (1.0 + PERTURBATION) for c in scene.shots[0].velocity_m_s]
    return [f"shots[0].velocity_m_s=[{v[0]!r}, {v[1]!r}, {v[2]!r}]"]


def noise_yardstick(seed_spread_value: float, perturbed_spread: float) -> float:
    """The noise a setting's difference is judged against: the larger of the two spreads."""
    values = [v for v in (seed_spread_value, perturbed_spread) if np.isfinite(v)]
    return float(max(values)) if values else float("nan")


def within_noise(difference, spread) -> bool:
    """A setting is within noise when its difference from the reference is no larger than the spread."""
    return bool(np.isfinite(difference) and np.isfinite(spread) and difference <= spread)


# --- settings and runs ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Setting:
    dt_s: float          # the time step actually used: 1 / (frame rate x steps per frame)
    steps_per_frame: int
    precision: str
    integrator: str
    inertia_scale: float = 1.0  # material.rotational_inertia_scale

    @property
    def label(self) -> str:
        inertia = f" inertia x{self.inertia_scale:g}" if self.inertia_scale != 1.0 else ""
        return f"{self.integrator} {self.precision}{inertia} dt {1e6 * self.dt_s:.3g} us"

    def overrides(self, seed: int = 1) -> list:
        # allow_unstable_dt only matters above the bound; below it the flag changes nothing
        return [f"sim.dt_s={self.dt_s!r}", f'sim.integrator="{self.integrator}"', "sim.allow_unstable_dt=true",
                f"sim.seed={seed}", f"material.rotational_inertia_scale={self.inertia_scale!r}"]


def frame_dt(dt_s: float, frame_rate_hz: float) -> tuple:
    """(steps per frame, dt actually used) for a requested dt, as `Scene.steps_per_frame` rounds it."""
    spf = max(1, math.ceil((1.0 / frame_rate_hz) / dt_s - 1e-9))
    return spf, 1.0 / (frame_rate_hz * spf)


INERTIA_SCALE = 2.0  # the rotational-inertia variant: at its own automatic step


def make_settings(bound_s: float, frame_rate_hz: float, quick: bool, scaled_bound_s: float | None = None) -> list:
    """The sweep; with scaled_bound_s (the wall's bound at INERTIA_SCALE) also Verlet f32 with
    scaled rotational inertia at that bound."""
    if quick:  # each code path once: the default, and Euler above the bound (the references run f64)
        combos = [(DEFAULT_FACTOR * bound_s, "f32", "verlet"), (BOUND_FACTORS[-1] * bound_s, "f32", "euler")]
    else:
        dts = [f * bound_s for f in BOUND_FACTORS]
        combos = [(dt, p, i) for i in ("verlet", "euler") for p in ("f32", "f64") for dt in dts]
    out = []
    for dt, precision, integrator in combos:
        spf, used = frame_dt(dt, frame_rate_hz)
        out.append(Setting(used, spf, precision, integrator))
    if scaled_bound_s is not None and not quick:
        spf, used = frame_dt(DEFAULT_FACTOR * scaled_bound_s, frame_rate_hz)
        out.append(Setting(used, spf, "f32", "verlet", INERTIA_SCALE))
    return out


def is_default(s: Setting, frame_rate_hz: float, bound_s: float) -> bool:
    """The engine's defaults: velocity Verlet, f32, the automatic step (the bound, rounded down)."""
    default_spf = frame_dt(DEFAULT_FACTOR * bound_s, frame_rate_hz)[0]
    return (s.integrator, s.precision, s.inertia_scale) == ("verlet", "f32", 1.0) and s.steps_per_frame == default_spf


def stepping_time(frame_times, compiled_in_first_frame: bool) -> float:
    """Seconds of stepping; an unsettled scene compiles its kernel in the first frame (~2 s here),
    so that frame is replaced by the median of the others."""
    ft = list(frame_times)
    if compiled_in_first_frame and len(ft) > 1:
        return float(sum(ft[1:]) + np.median(ft[1:]))
    return float(sum(ft))


def _simulate(scene, precision, frames, bar, on_frame, on_start=None):
    """Step `frames` frames, calling on_frame(sim) after each (on_start(sim) before the first);
    returns (sim, frame times, status)."""
    from sim.simulation import Simulation, SimulationDiverged
    try:
        sim = Simulation.from_scene(scene, arch="cpu", precision=precision)
    except ValueError as exc:  # settling at an unstable dt blows up inside the constructor, whose
        # energies() then fails on non-finite positions (scipy's k-d tree), not with SimulationDiverged
        return None, [], f"diverged while settling: {str(exc)[:80]}"
    if on_start is not None:
        on_start(sim)
    times, status = [], "ok"
    for _ in range(frames):
        before = sim.wall_time_s
        sim.step_frame()
        times.append(sim.wall_time_s - before)
        try:
            sim.check_health()
        except SimulationDiverged as exc:
            status = f"diverged at frame {sim.frames_done}: {str(exc).split(':')[0]}"
            break
        on_frame(sim)
        if bar is not None:
            bar.update(1)
    return sim, times, status


def _summary(sim) -> dict:
    """sim.summary(), or the keys used here as nan when the state is no longer finite (the summary's
    energies build a k-d tree of the positions, which refuses NaN)."""
    try:
        return sim.summary()
    except ValueError:
        nan = float("nan")
        return {"bonds_broken": -1, "anchors_broken": -1, "settle_time_s": sim.settle_time_s,
                "elements": sim.model.n_elements, "bonds": sim.model.n_bonds, "largest_fragment_fraction": nan,
                "shape_iou": nan, "fragment_count": -1, "fragment_masses_kg": [], "fragments": [],
                "rosin_rammler_d63_m": nan, "rosin_rammler_k": nan,
                "stable_dt_estimate_s": sim.model.stable_dt_estimate()}


def _failed(status: str, scene) -> dict:
    """The result of a run that never got to its first frame."""
    return {"status": status, "frames": 0, "wall_s": float("nan"), "elements": scene.wall.elements,
            "bonds_broken": -1, "anchors_broken": -1}


def run_elastic(setting: Setting, seconds: float, bar=None) -> dict:
    from sim import load_scene
    scene = load_scene(ELASTIC_SCENE, ELASTIC_OVERRIDES + setting.overrides())
    frames = max(1, round(seconds * scene.sim.frame_rate_hz))
    # E(0) counts the ball too: energies() sees only launched balls, and the first step launches it
    shot = scene.shots[0]
    from sim.build.model import ball_mass_inertia
    ball_mass, _ = ball_mass_inertia(shot.radius_m, shot.density_kg_m3)
    ball_ke = 0.5 * ball_mass * float(np.dot(shot.velocity_m_s, shot.velocity_m_s))
    ball_pe = -ball_mass * float(np.dot(scene.sim.gravity_m_s2, shot.position_m))
    e0, pos, energy = {}, [], []

    def start(sim):
        e0["j"] = sim.energies()["total_j"] + ball_ke + ball_pe

    def record(sim):
        snap = sim.state.to_numpy()
        pos.append(snap["elem_pos"].astype(np.float64))
        energy.append(sim.energies(snap)["total_j"])

    sim, times, status = _simulate(scene, setting.precision, frames, bar, record, start)
    if sim is None:
        return _failed(status, scene)
    s = _summary(sim)
    return {"status": status, "frames": len(pos), "wall_s": stepping_time(times, scene.wall.settle_s <= 0),
            "first_frame_s": times[0], "median_frame_s": float(np.median(times)),
            "pos": np.array(pos), "energy": np.array(energy), "e0_j": e0["j"], "ball_kinetic_j": ball_ke,
            "radius_m": float(sim.model.elem_radius), "elements": sim.model.n_elements, "bonds": sim.model.n_bonds,
            "bonds_broken": s["bonds_broken"], "anchors_broken": s["anchors_broken"],
            "stable_dt_estimate_s": sim.model.stable_dt_estimate()}


def run_fracture(setting: Setting, seconds: float, seed: int, extra: list, bar=None) -> dict:
    from sim import load_scene
    scene = load_scene(FRACTURE_SCENE, FRACTURE_OVERRIDES + extra + setting.overrides(seed))
    frames = max(1, round(seconds * scene.sim.frame_rate_hz))
    sim, times, status = _simulate(scene, setting.precision, frames, bar, lambda sim: None)
    if sim is None:
        return {**_failed(status, scene), "seed": seed}
    s = _summary(sim)
    return {"status": status, "frames": sim.frames_done, "seed": seed,
            "wall_s": stepping_time(times, scene.wall.settle_s <= 0), "settle_wall_s": s["settle_time_s"],
            "first_frame_s": times[0], "median_frame_s": float(np.median(times)),
            "elements": s["elements"], "bonds": s["bonds"], "bonds_broken": s["bonds_broken"],
            "bonds_broken_fraction": s["bonds_broken"] / max(1, s["bonds"]),
            "largest_fragment_fraction": s["largest_fragment_fraction"], "shape_iou": s["shape_iou"],
            "fragment_count": s["fragment_count"], "fragment_masses_kg": s["fragment_masses_kg"],
            "fragment_elements": s["fragments"],
            "rosin_rammler_d63_m": s["rosin_rammler_d63_m"], "rosin_rammler_k": s["rosin_rammler_k"],
            "stable_dt_estimate_s": s["stable_dt_estimate_s"]}


def _json_run(res: dict) -> dict:
    """A run's results for the JSON: fragment sizes as element counts (all elements weigh the same),
    no trajectories."""
    return {k: v for k, v in res.items() if k not in ("pos", "energy", "fragment_masses_kg")}


def fracture_distance(measure: str, a: dict, b: dict) -> float:
    if measure == "fragment_size_ks":
        return fragment_size_ks(a["fragment_masses_kg"], b["fragment_masses_kg"])
    return abs(float(a[measure]) - float(b[measure]))


# --- output --------------------------------------------------------------------------------------
def _fmt(x, on_front=False) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    text = "0" if x == 0 else f"{x:.2g}" if abs(x) < 1e-3 else f"{x:.4f}"
    return f"**{text}**" if on_front else text


def markdown_table(rows) -> str:
    measures = {**ELASTIC_MEASURES, **FRACTURE_MEASURES}
    head = ["setting", "steps/frame", "elastic wall s", "fracture wall s", *measures.values(),
            "fracture within noise", "on Pareto front"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        name = r["setting"] + (" (default)" if r["default"] else "")
        cells = [name, str(r["steps_per_frame"]), _fmt(r["elastic"]["wall_s"]), _fmt(r["fracture"]["wall_s"])]
        for m in measures:
            cells.append(_fmt(r["errors"][m], r["pareto"][m]))
        noise = r["within_noise"]
        cells.append("yes" if all(noise.values()) else
                     "no (" + ", ".join(m.replace("_fraction", "").replace("_", " ") for m, ok in noise.items() if not ok) + ")")
        cells.append(f"{sum(r['pareto'].values())} / {len(measures)}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(rows, spread, path: Path, title: str):  # spread: the noise yardstick per fracture measure
    measures = {**ELASTIC_MEASURES, **FRACTURE_MEASURES}
    colours = {("verlet", "f32"): "tab:blue", ("verlet", "f64"): "tab:cyan",
               ("euler", "f32"): "tab:red", ("euler", "f64"): "tab:orange"}
    from matplotlib.ticker import FuncFormatter
    fig, axes = figure(2, 3, figsize=(15, 8.5), dpi=110)
    for ax, (m, name) in zip(axes.flat, measures.items()):
        scene = "elastic" if m in ELASTIC_MEASURES else "fracture"
        t = np.array([r[scene]["wall_s"] for r in rows], dtype=float)
        e = np.array([np.nan if r["errors"][m] is None else r["errors"][m] for r in rows], dtype=float)
        positive = e[np.isfinite(e) & (e > 0)]
        floor = positive.min() / 3.0 if len(positive) else 1e-6  # log axes: an error of 0 is drawn here
        shown = np.where(e > 0, e, floor)
        for (integ, prec), colour in colours.items():
            idx = [i for i, r in enumerate(rows) if (r["integrator"], r["precision"]) == (integ, prec)
                   and r.get("inertia_scale", 1.0) == 1.0 and np.isfinite(e[i])]
            idx.sort(key=lambda i: t[i])
            if idx:
                ax.plot(t[idx], shown[idx], "o-", color=colour, ms=5, lw=1, label=f"{integ} {prec}")
        front = np.array([r["pareto"][m] for r in rows])
        order = np.flatnonzero(front)[np.argsort(t[front])]
        if len(order):
            ax.step(t[order], shown[order], "k--", where="post", lw=0.8)
            ax.plot(t[order], shown[order], "o", mfc="none", mec="k", ms=11, mew=1.3, label="Pareto front")
        for i, r in enumerate(rows):
            if r["default"] and np.isfinite(e[i]):
                ax.plot(t[i], shown[i], "*", color="gold", mec="k", ms=16, zorder=5, label="default (verlet f32, automatic dt)")
            if r.get("inertia_scale", 1.0) != 1.0 and np.isfinite(e[i]):
                ax.plot(t[i], shown[i], "D", color="tab:green", mec="k", ms=8, zorder=5, label=f"verlet f32 inertia x{r['inertia_scale']:g}")
        if m == "rms_position_error_r":
            ax.axhline(POSITION_TOLERANCE_R, color="grey", ls=":", lw=1, label="1 % of a radius")
        if m in spread and np.isfinite(spread[m]) and spread[m] > 0:
            ax.axhline(spread[m], color="grey", ls=":", lw=1, label="reference noise (seed or perturbed spread)")
        if (e == 0).any():
            ax.axhline(floor, color="lightgrey", lw=0.6)
            ax.text(0.01, 0.02, "error 0: drawn at the bottom line", transform=ax.transAxes, fontsize=7, color="grey")
        ax.set_xscale("log")
        ax.set_yscale("log")
        plain = FuncFormatter(lambda v, _: f"{v:g}")  # the runs span under a decade
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_formatter(plain)
        ax.set_xlabel(f"wall time of the {scene} run (s)")
        ax.set_title(f"{scene}: {name}", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes.flat[0].legend(fontsize=7, loc="best")
    axes.flat[2].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=11)
    save_figure(fig, path)


# --- main ----------------------------------------------------------------------------------------
def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("\n", " "),
                                 epilog="\n\n".join(__doc__.split("\n\n")[2:]),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="a smoke test: 330-element fracture wall, 2 settings, short runs, 2 seeds, reference at "
                         "dt / 2 (under a minute); writes to a temporary folder unless --out is given")
    ap.add_argument("--seconds", type=float, default=None,
                    help="simulated seconds of the fracture scene (default 0.35: the first shot only; 0.12 with --quick)")
    ap.add_argument("--elastic-seconds", type=float, default=None,
                    help="simulated seconds of the elastic impact (default 0.5; 0.1 with --quick)")
    ap.add_argument("--seeds", type=int, default=None,
                    help="packing seeds of the fracture reference, for the noise yardstick (default 5; 2 with --quick; at least 2): with 3 the spread of a first hit that moves a handful of elements between fragments was as thin as 2 elements")
    ap.add_argument("--ref-divisor", type=int, default=None,
                    help="the reference's dt is the default (automatic) step / this (default 4; 2 with --quick)")
    ap.add_argument("--out", type=Path, default=None,
                    help="JSON results path; the plot goes beside it as <stem>.png (default "
                         "bench/results/work_precision.json and docs/img/work_precision.png)")
    args = ap.parse_args(argv)
    q = args.quick
    args.seconds = args.seconds if args.seconds is not None else (0.12 if q else 0.35)
    args.elastic_seconds = args.elastic_seconds if args.elastic_seconds is not None else (0.1 if q else 0.5)
    args.seeds = args.seeds if args.seeds is not None else (2 if q else 5)
    args.ref_divisor = args.ref_divisor if args.ref_divisor is not None else (2 if q else 4)
    if args.seeds < 2:
        ap.error("--seeds must be at least 2 (the seed spread needs two references)")
    if min(args.seconds, args.elastic_seconds) <= 0 or args.ref_divisor < 1:
        ap.error("--seconds and --elastic-seconds must be > 0, --ref-divisor >= 1")
    if args.out is None and q:
        args.out = Path(tempfile.gettempdir()) / "shatterbox_work_precision_quick" / "work_precision.json"
    return args


def main(argv=None):
    args = parse_args(argv)
    from tqdm import tqdm
    from sim import build_model, load_scene
    extra = QUICK_FRACTURE_OVERRIDES if args.quick else []
    base = load_scene(FRACTURE_SCENE, FRACTURE_OVERRIDES + extra)
    fps = base.sim.frame_rate_hz
    assert load_scene(ELASTIC_SCENE).sim.frame_rate_hz == fps, "both scenes must share a frame rate"
    bound = build_model(base, with_cells=False).stable_dt_estimate()  # the packing of seed 1
    scaled = build_model(load_scene(FRACTURE_SCENE, FRACTURE_OVERRIDES + extra + [
        f"material.rotational_inertia_scale={INERTIA_SCALE}"]), with_cells=False).stable_dt_estimate()
    settings = make_settings(bound, fps, args.quick, scaled)
    ref_spf, ref_dt = frame_dt(DEFAULT_FACTOR * bound / args.ref_divisor, fps)
    reference = Setting(ref_dt, ref_spf, "f64", "verlet")

    # One Taichi precision per process at a time (switching re-initialises Taichi and invalidates every
    # field), so all f64 runs go first; each run keeps only numpy results.
    jobs = [("elastic", reference, 1)] + [("fracture", reference, s) for s in range(1, args.seeds + 1)]
    jobs += [("perturbed", reference, 1)]
    jobs += [(kind, s, 1) for s in settings for kind in ("elastic", "fracture")]
    jobs.sort(key=lambda j: j[1].precision != "f64")
    frames = {"elastic": max(1, round(args.elastic_seconds * fps)), "fracture": max(1, round(args.seconds * fps))}
    frames["perturbed"] = frames["fracture"]
    # a rough time estimate: stepping and settling at ELEMENT_STEPS_PER_S, plus ~5 s per run of
    # building, field set-up and kernel compilation
    elements = {"elastic": load_scene(ELASTIC_SCENE).wall.elements, "fracture": base.wall.elements}
    settle_s = {"elastic": load_scene(ELASTIC_SCENE).wall.settle_s, "fracture": base.wall.settle_s}
    elements["perturbed"], settle_s["perturbed"] = elements["fracture"], settle_s["fracture"]
    steps = {j: (frames[j[0]] + settle_s[j[0]] * fps) * j[1].steps_per_frame for j in jobs}
    estimate = sum(elements[j[0]] * n for j, n in steps.items()) / ELEMENT_STEPS_PER_S + 5.0 * len(jobs)
    print(f"{len(settings)} settings x 2 scenes + {1 + args.seeds} reference runs ({reference.label}): "
          f"{sum(steps.values()):,.0f} steps (settling included); fracture wall bound {1e6 * bound:.3g} us; "
          f"roughly {estimate / 60:.0f} min at {ELEMENT_STEPS_PER_S:.0e} element-steps/s", flush=True)
    results, refs = {}, {}
    t_start = time.perf_counter()
    outer = tqdm(jobs, unit="run", file=sys.stderr, desc="work-precision")
    for kind, setting, seed in outer:
        is_ref = setting is reference
        outer.set_postfix_str(f"{kind} {setting.label}{' reference seed %d' % seed if is_ref else ''}")
        with tqdm(total=frames[kind], unit="frame", leave=False, file=sys.stderr, desc=kind) as bar:
            if kind == "elastic":
                res = run_elastic(setting, args.elastic_seconds, bar)
            elif kind == "perturbed":
                res = run_fracture(setting, args.seconds, seed, extra + perturbed_shot(base), bar)
            else:
                res = run_fracture(setting, args.seconds, seed, extra, bar)
        if res["status"] != "ok":
            tqdm.write(f"  {kind} {setting.label}: {res['status']}", file=sys.stderr)
        (refs if is_ref else results)[(kind, setting, seed)] = res
    outer.close()

    # --- errors against the references --------------------------------------------------------
    eref = refs[("elastic", reference, 1)]
    frefs = [refs[("fracture", reference, s)] for s in range(1, args.seeds + 1)]
    failed = [f"{kind} seed {seed}: {r['status']}" for (kind, _, seed), r in refs.items() if r["status"] != "ok"]
    if failed:
        raise SystemExit(f"a reference run failed, nothing to compare with: {'; '.join(failed)}")
    spread = {m: seed_spread(frefs[0], frefs[1:], lambda a, b, m=m: fracture_distance(m, a, b))
              for m in FRACTURE_MEASURES}
    pref = refs[("perturbed", reference, 1)]
    perturbed = {m: fracture_distance(m, pref, frefs[0]) for m in FRACTURE_MEASURES}
    noise = {m: noise_yardstick(spread[m], perturbed[m]) for m in FRACTURE_MEASURES}
    rows = []
    for s in settings:
        el, fr = results[("elastic", s, 1)], results[("fracture", s, 1)]
        errors = dict.fromkeys({**ELASTIC_MEASURES, **FRACTURE_MEASURES}, None)
        if el["status"] == "ok":
            errors["rms_position_error_r"] = rms_position_error(el["pos"], eref["pos"], eref["radius_m"])
            errors["energy_drift"] = energy_drift(el["energy"], el["e0_j"], el["ball_kinetic_j"])
        if fr["status"] == "ok":
            for m in FRACTURE_MEASURES:
                errors[m] = fracture_distance(m, fr, frefs[0])
        rows.append({"setting": s.label, "dt_s": s.dt_s, "steps_per_frame": s.steps_per_frame,
                     "precision": s.precision, "integrator": s.integrator, "inertia_scale": s.inertia_scale,
                     "dt_over_bound": s.dt_s / bound,
                     "default": is_default(s, fps, bound), "errors": errors,
                     "within_noise": {m: within_noise(np.nan if errors[m] is None else errors[m], noise[m])
                                      for m in FRACTURE_MEASURES},
                     "elastic": _json_run(el),
                     "fracture": _json_run(fr)})
    for m in {**ELASTIC_MEASURES, **FRACTURE_MEASURES}:
        scene = "elastic" if m in ELASTIC_MEASURES else "fracture"
        t = [r[scene]["wall_s"] if r[scene]["status"] == "ok" else np.nan for r in rows]
        front = pareto_front(t, [np.nan if r["errors"][m] is None else r["errors"][m] for r in rows])
        for r, f in zip(rows, front):
            r.setdefault("pareto", {})[m] = bool(f)
    for r in rows:  # the recommendation's test: elastic error under 1 % of a radius, fracture within noise
        rms = r["errors"]["rms_position_error_r"]
        r["acceptable"] = bool(rms is not None and rms <= POSITION_TOLERANCE_R and all(r["within_noise"].values()))

    broke = [r["setting"] for r in rows if r["elastic"]["status"] == "ok"
             and (r["elastic"]["bonds_broken"] or r["elastic"]["anchors_broken"])]
    if broke or eref["bonds_broken"] or eref["anchors_broken"]:
        print(f"warning: bonds or anchors broke in the elastic runs of {broke or 'the reference'}: not elastic")
    table = markdown_table(rows)
    ok = [r for r in rows if r["acceptable"]]
    default = next(r for r in rows if r["default"])
    if ok:
        best = min(ok, key=lambda r: r["fracture"]["wall_s"])
        recommendation = (f"{best['setting']} ({best['steps_per_frame']} steps/frame): the fastest setting with the "
                          f"elastic RMS position error under {100 * POSITION_TOLERANCE_R:g} % of a radius and every "
                          f"fracture measure within the reference's noise; fracture run "
                          f"{best['fracture']['wall_s']:.1f} s against {default['fracture']['wall_s']:.1f} s for the "
                          f"default ({default['fracture']['wall_s'] / best['fracture']['wall_s']:.2f} x faster); on "
                          f"{sum(best['pareto'].values())} of {len(best['pareto'])} Pareto fronts")
    else:
        best = None
        recommendation = (f"no setting keeps the elastic RMS position error under {100 * POSITION_TOLERANCE_R:g} % of a "
                          f"radius with every fracture measure within the reference's noise")
    print()
    print(f"Reference: {reference.label} ({reference.steps_per_frame} steps/frame), f64; elastic run "
          f"{eref['wall_s']:.1f} s (its own energy drift {energy_drift(eref['energy'], eref['e0_j'], eref['ball_kinetic_j']):.2g}); "
          f"fracture seeds 1-{args.seeds}: bonds broken "
          + ", ".join(f"{f['bonds_broken_fraction']:.4f}" for f in frefs) + "; largest fragment "
          + ", ".join(f"{f['largest_fragment_fraction']:.4f}" for f in frefs) + "; shape IoU "
          + ", ".join(f"{f['shape_iou']:.4f}" for f in frefs))
    print("Seed spread: " + ", ".join(f"{m} {spread[m]:.4g}" for m in FRACTURE_MEASURES))
    print(f"Perturbed spread (seed 1, ball {PERTURBATION:g} faster): "
          + ", ".join(f"{m} {perturbed[m]:.4g}" for m in FRACTURE_MEASURES))
    print()
    print(table)
    print()
    print("Bold: on that measure's Pareto front (no setting both faster and more accurate).")
    print(f"Pareto front recommends: {recommendation}")

    title = (f"work-precision on arch cpu ({machine()}): elastic tiny wall {args.elastic_seconds:g} s, "
             f"fracture {'quick wall' if args.quick else 'default scene'} {args.seconds:g} s; reference {reference.label}")
    data = {
        "machine": machine(), "arch": "cpu", "quick": args.quick,
        "config": {"seconds": args.seconds, "elastic_seconds": args.elastic_seconds, "seeds": args.seeds,
                   "ref_divisor": args.ref_divisor, "frame_rate_hz": fps, "default_dt_s": frame_dt(DEFAULT_FACTOR * bound, fps)[1],
                   "fracture_bound_s": bound, "bound_factors": BOUND_FACTORS,
                   "elastic_bound_s": eref["stable_dt_estimate_s"],
                   "position_tolerance_r": POSITION_TOLERANCE_R,
                   "elastic_scene": str(ELASTIC_SCENE.relative_to(ROOT)), "elastic_overrides": ELASTIC_OVERRIDES,
                   "fracture_scene": str(FRACTURE_SCENE.relative_to(ROOT)), "fracture_overrides": FRACTURE_OVERRIDES + extra},
        "measures": {**ELASTIC_MEASURES, **FRACTURE_MEASURES},
        "reference": {"setting": reference.label, "dt_s": reference.dt_s, "steps_per_frame": reference.steps_per_frame,
                      "elastic": {**_json_run(eref),
                                  "energy_drift": energy_drift(eref["energy"], eref["e0_j"], eref["ball_kinetic_j"])},
                      "fracture": [_json_run(f) for f in frefs]},
        "seed_spread": spread, "perturbed_spread": perturbed, "noise": noise, "perturbation": PERTURBATION,
        "perturbed_reference": _json_run(pref),
        "rows": rows,
        "recommended": best["setting"] if best else None,
        "recommendation": recommendation,
        "markdown_table": table,
        "total_wall_s": time.perf_counter() - t_start,
    }
    if args.out is None:
        json_path, png_path = save_results("work_precision", data), PLOT
    else:
        json_path, png_path = args.out, args.out.with_suffix(".png")
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(data, indent=1))  # the format save_results writes
    plot(rows, noise, png_path, title)
    print(f"wrote {json_path} and {png_path} ({data['total_wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
