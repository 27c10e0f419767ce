"""Fine debris (paper 3.1): small chips shed by elements that take a hit, for the picture.

The model (`sim.scene.DebrisSpec` documents every constant):

- *Energy* (the paper: "the spring energy given to an element in the collision computation"). The
  step kernel records, while debris are on, each element's peak contact spring energy
  (0.5 k delta^2 of its contacts with balls and the floor, half of each element-element contact;
  `State.elem_contact_peak`), and, when a bond breaks, the spring energy it held
  (`State.bond_break_energy`), half of which is released into each of its two elements. Once per
  frame `Debris.advance` adds the bond energy released since the last call to an accumulator;
  what an element has been delivered is that plus its peak contact energy.
- *Emission.* An element delivered at least the threshold E_th sheds `pieces_per_event` pieces
  (at most `max_events_per_element` times), and its accumulator and peak restart from zero. The
  piece sizes follow Rosin-Rammler, P(size < d) = 1 - exp(-(d / d_c)^m), sampled by inverting it,
  d = d_c (-ln(1 - u))^(1/m), with d_c = f_c 2r (E_th / E)^a: more energy, finer debris
  (a = 1: Rittinger's law). Sizes are clamped to [f_min 2r, 2r] (no chip is larger than its element). Each piece is drawn as its
  element's Voronoi cell scaled by size / 2r. It starts inside its element with the element's
  velocity plus a random direction at the speed that gives the pieces `kinetic_fraction` of E,
  and a random spin.
- *Motion.* Ballistic under `Control.gravity` (exact for constant gravity), sub-stepped at
  `time_step_s`; a floor impact reverses the normal speed times the restitution and takes a
  Coulomb friction impulse off the tangential one; a piece whose bounce falls below `REST_SPEED`
  lies on the floor and slides to a stop under friction. Debris do not act on the elements.

Randomness comes from a hash of (seed, element, event, piece), so a run is repeatable and
emission does not depend on thread order (the emission loop is serial: one pass over the
elements per frame). Slots are a ring: when all are used, the oldest debris is recycled.

With debris off (`scene.debris.enabled = false`) no `Debris` is made: nothing is allocated and no
kernel runs, so the stepping costs exactly what it does without this module.
"""

import math

import numpy as np
import taichi as ti

from sim.step.quat import quat_from_rotvec, quat_mul

REST_SPEED = 0.05   # m/s: a bounce slower than this ends in lying on the floor
FALL_LIMIT = 50.0   # m below the floor (or the wall) at which a falling piece is retired
CONTACT_RADIUS = 0.7  # a piece touches the floor at this x its size / 2 (a cell's inscribed-ish radius)


def rosin_rammler_cdf(d, d_c, m):
    """Fraction of pieces smaller than d."""
    return 1.0 - np.exp(-(np.asarray(d, dtype=np.float64) / d_c) ** m)


@ti.func
def _hash(x):
    """lowbias32 integer hash (u32 -> u32)."""
    x ^= x >> 16
    x *= ti.u32(0x7FEB352D)
    x ^= x >> 15
    x *= ti.u32(0x846CA68B)
    x ^= x >> 16
    return x


@ti.func
def _uniform(key, k):
    """A float in [0, 1) from a hashed key and a counter."""
    return ti.cast(_hash(key + ti.u32(k) * ti.u32(0x9E3779B9)) >> 8, ti.f32) / 16777216.0


@ti.func
def _unit_vector(key, k):
    """A direction uniform on the sphere."""
    z = 2.0 * _uniform(key, k) - 1.0
    phi = 2.0 * math.pi * _uniform(key, k + 1)
    s = ti.sqrt(ti.max(0.0, 1.0 - z * z))
    return ti.Vector([s * ti.cos(phi), s * ti.sin(phi), z])


@ti.func
def _friction_factor(v, dv):
    """The factor on v's horizontal part that takes up to dv off its speed (Coulomb friction)."""
    speed = ti.sqrt(v[0] * v[0] + v[2] * v[2])
    return 0.0 if speed <= dv else 1.0 - dv / speed


@ti.data_oriented
class DebrisParams:
    """The spec's numbers as 0-D fields (read as `sp.name[None]`): another spec reuses the kernel."""

    def __init__(self, spec):
        import dataclasses
        # each field's type from the spec's declared default, not from this run's value (a 1 given
        # for a float would otherwise make an integer field for every later simulation)
        numbers = [f for f in dataclasses.fields(spec) if isinstance(f.default, (int, float))
                   and not isinstance(f.default, bool) and f.name != "max_pieces"]
        self.names = [f.name for f in numbers]
        for f in numbers:
            setattr(self, f.name, ti.field(ti.i32 if isinstance(f.default, int) else float, ()))
        for name in ("diameter", "floor_y", "retire_y"):
            setattr(self, name, ti.field(float, ()))
        self.seed = ti.field(ti.u32, ())

    def assign(self, spec, **extra):
        for name in self.names:
            getattr(self, name)[None] = getattr(spec, name)
        for name, value in extra.items():
            getattr(self, name)[None] = value


@ti.data_oriented
class Debris:
    """The debris of one simulation: a ring of `spec.max_pieces` slots and per-element energy.

    Fields (read by renderers): `pos`, `quat`, `scale` (piece size / element diameter), `owner`
    (whose cell it copies), `alive`; `vel`, `omega`, `resting`; `count[None]` pieces ever shed.
    """

    def __init__(self, model_fields, state, control, n_elements: int, max_pieces: int, floor_on: bool):
        """Fields and kernel for one workspace (`sim.step.workspace`); `configure` sets a run's spec."""
        self.model, self.state, self.control = model_fields, state, control
        self.n, self.cap, self.floor_on = n_elements, int(max_pieces), bool(floor_on)
        self.sp = None
        cap, n = self.cap, self.n
        self.pos = ti.Vector.field(3, float, cap)
        self.vel = ti.Vector.field(3, float, cap)
        self.quat = ti.Vector.field(4, float, cap)
        self.omega = ti.Vector.field(3, float, cap)
        self.scale = ti.field(float, cap)
        self.owner = ti.field(ti.i32, cap)
        self.alive = ti.field(ti.i32, cap)
        self.resting = ti.field(ti.i32, cap)
        self.elem_energy = ti.field(float, n)     # released energy not yet shed as debris, J
        self.elem_events = ti.field(ti.i32, n)
        self.count = ti.field(ti.i32, ())         # pieces shed so far (the ring cursor is count % cap)
        self.events = ti.field(ti.i32, ())
        self.window = ti.Vector.field(3, float, ())  # (t_prev, t_now, sub-step) of the current advance, s
        self.last_time = 0.0

    def configure(self, model, spec, seed: int = 0):
        """A run's debris settings and model (element size, floor) as run-time values; empty slots."""
        if self.sp is None:
            self.sp = DebrisParams(spec)
        self.spec = spec
        floor = model.scene.floor
        retire_y = (floor.height_m if floor.enabled else float(model.elem_pos0[:, 1].min())) - FALL_LIMIT
        self.sp.assign(spec, diameter=2.0 * model.elem_radius, floor_y=floor.height_m, retire_y=retire_y,
                       seed=int(seed) & 0xFFFFFFFF)
        self.reset()

    def reset(self):
        self.alive.fill(0)
        self.resting.fill(0)
        self.scale.fill(0.0)
        self.elem_energy.fill(0.0)
        self.elem_events.fill(0)
        self.count[None] = 0
        self.events[None] = 0
        self.last_time = 0.0

    def advance(self, t_now: float):
        """Shed debris for the bonds broken since the last call and move every piece to t_now
        (one kernel launch)."""
        span = max(0.0, t_now - self.last_time)
        substeps = max(1, math.ceil(span / self.spec.time_step_s - 1e-9)) if span > 0 else 0
        self.window[None] = [self.last_time, t_now, span / max(substeps, 1)]
        self._advance(substeps)
        self.last_time = t_now

    def spawn(self, position, velocity, scale: float, owner: int = 0, omega=(0.0, 0.0, 0.0)) -> int:
        """Put one piece into the next slot by hand (tests, interactive tools); returns the slot."""
        slot = self.count[None] % self.cap
        self.pos[slot] = list(map(float, position))
        self.vel[slot] = list(map(float, velocity))
        self.omega[slot] = list(map(float, omega))
        self.quat[slot] = [1.0, 0.0, 0.0, 0.0]
        self.scale[slot], self.owner[slot], self.alive[slot], self.resting[slot] = float(scale), int(owner), 1, 0
        self.count[None] += 1
        return slot

    def n_alive(self) -> int:
        return int(self.alive.to_numpy().sum())

    def to_numpy(self) -> dict:
        alive = self.alive.to_numpy().astype(bool)
        return {"pos": self.pos.to_numpy()[alive], "vel": self.vel.to_numpy()[alive],
                "scale": self.scale.to_numpy()[alive], "owner": self.owner.to_numpy()[alive],
                "resting": self.resting.to_numpy()[alive].astype(bool), "slot": np.flatnonzero(alive)}

    # ------------------------------------------------------------------ the kernel
    @ti.kernel
    def _advance(self, substeps: ti.i32):
        t_prev, t_now, h = self.window[None][0], self.window[None][1], self.window[None][2]
        self._gather(t_prev, t_now)
        self._emit()
        for d in range(self.cap):
            if self.alive[d]:
                for _ in range(substeps):
                    self._substep(d, h)

    @ti.func
    def _gather(self, t_prev, t_now):
        s, md = self.state, self.model
        for i in range(self.n):  # each element sums its own bonds: no atomics, thread-order free
            released = 0.0
            for e in range(md.adj_offset[i], md.adj_offset[i + 1]):
                m = md.adj_bond[e]
                t = s.bond_broken_time[m]
                if t > t_prev and t <= t_now:
                    released += 0.5 * s.bond_break_energy[m]
            self.elem_energy[i] += released

    @ti.func
    def _delivered(self, i):
        """Spring energy delivered to element i since it last shed: the bond energy released into
        it plus the peak (not the sum: a ball resting on it is not a new collision each step)
        contact spring energy of its collisions."""
        return self.elem_energy[i] + self.state.elem_contact_peak[i]

    @ti.func
    def _emit(self):
        sp = self.sp
        s = self.state
        e_th, d = sp.energy_threshold_j[None], sp.diameter[None]
        pieces = sp.pieces_per_event[None]
        ti.loop_config(serialize=True)  # slots are handed out in element order: repeatable
        for i in range(self.n):
            energy = self._delivered(i)
            if energy >= e_th and self.elem_events[i] < sp.max_events_per_element[None]:
                key = _hash(sp.seed[None] ^ _hash(ti.u32(i) * ti.u32(0x27D4EB2F) + ti.u32(self.elem_events[i])))
                d_c = ti.max(sp.characteristic_size_fraction[None] * d * (e_th / energy) ** sp.size_energy_exponent[None],
                             sp.min_size_fraction[None] * d)
                first = self.count[None]
                volume = 0.0
                for k in range(pieces):  # Rosin-Rammler sizes by inverting its CDF
                    u = _uniform(key, 8 * k)
                    size = d_c * (-ti.log(1.0 - u)) ** (1.0 / sp.rosin_rammler_shape[None])
                    size = ti.min(ti.max(size, sp.min_size_fraction[None] * d), d)  # no chip larger than its element
                    slot = (first + k) % self.cap
                    self.scale[slot] = size / d
                    volume += size ** 3
                # the pieces share kinetic_fraction x E: one speed for all, from their total mass
                density = 1.0 / (self.model.elem_inv_mass[i] * d ** 3)  # the element's mass per d^3
                speed = ti.min(sp.max_speed_m_s[None], ti.sqrt(2.0 * sp.kinetic_fraction[None] * energy / (density * volume)))
                for k in range(pieces):
                    slot = (first + k) % self.cap
                    r_off = 0.5 * (0.5 * d) * _uniform(key, 8 * k + 1)
                    self.pos[slot] = ti.cast(s.elem_pos[i], float) + r_off * _unit_vector(key, 8 * k + 2)
                    self.vel[slot] = s.elem_vel[i] + speed * _unit_vector(key, 8 * k + 4)
                    self.omega[slot] = sp.max_spin_rad_s[None] * _uniform(key, 8 * k + 6) * _unit_vector(key, 8 * k + 7)
                    self.quat[slot] = s.elem_quat[i]
                    self.owner[slot] = i
                    self.alive[slot] = 1
                    self.resting[slot] = 0
                self.count[None] = first + pieces
                self.events[None] += 1
                self.elem_events[i] += 1
                self.elem_energy[i] = 0.0
                s.elem_contact_peak[i] = 0.0

    @ti.func
    def _substep(self, d, h):
        sp = self.sp
        g = self.control.gravity[None]
        floor_y, e, mu = sp.floor_y[None], sp.restitution[None], sp.friction_coefficient[None]
        x, v = self.pos[d], self.vel[d]
        if self.resting[d] == 0:
            x += v * h + 0.5 * g * h * h  # exact for constant gravity
            v += g * h
            self.quat[d] = quat_mul(quat_from_rotvec(self.omega[d] * h), self.quat[d]).normalized()
        rc = CONTACT_RADIUS * 0.5 * sp.diameter[None] * self.scale[d]
        if ti.static(self.floor_on):
            if x[1] - rc < floor_y:
                x[1] = floor_y + rc
                if v[1] < 0.0:  # an impact: restitution on the normal speed, Coulomb impulse on the rest
                    vn = -v[1]
                    v[1] = e * vn
                    f = _friction_factor(v, mu * (1.0 + e) * vn)
                    v[0], v[2] = f * v[0], f * v[2]
                    self.omega[d] *= 0.5
                    if v[1] < REST_SPEED:
                        v[1] = 0.0
                        self.resting[d] = 1
            if self.resting[d]:  # lying on the floor: slides to a stop, stops spinning
                v[1] = 0.0
                f = _friction_factor(v, mu * ti.abs(g[1]) * h)
                v[0], v[2] = f * v[0], f * v[2]
                self.omega[d] = ti.Vector([0.0, 0.0, 0.0])
                x += v * h
        if x[1] < sp.retire_y[None]:
            self.alive[d] = 0
        self.pos[d], self.vel[d] = x, v
