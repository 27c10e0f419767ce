"""Fine debris: shed at the energy threshold, Rosin-Rammler sizes, ballistic flight, floor bounce
and rest, no effect on the elements, and no kernel launch at all when they are off."""
import numpy as np
import pytest
from conftest import SCENES, precision_for, tol, cpu_only

from sim import Simulation, load_scene
from sim.step.debris import CONTACT_RADIUS, rosin_rammler_cdf

G = 9.81


def make_sim(path, arch, overrides=()):
    return Simulation.from_scene(load_scene(path, list(overrides)), arch=arch, precision=precision_for(arch))


# --- shedding -----------------------------------------------------------------------------------
BREAK_STRAIN = 5e-4  # the pair's stretch amplitude is ~7.8e-4: it breaks on the way out


def break_pair(arch, threshold_j, overrides=()):
    """Two bonded elements flying apart until their bond breaks; returns (sim, bond energy)."""
    sim = make_sim(SCENES / "two_bonded.toml", arch, [
        f"material.bond_break_strain={BREAK_STRAIN}", "debris.enabled=true",
        f"debris.energy_threshold_j={threshold_j!r}", "debris.pieces_per_event=5", *overrides])
    for _ in range(60):
        sim.step_frame()
    snap = sim.state.to_numpy()
    assert not snap["bond_intact"][0]
    return sim, float(snap["bond_break_energy"][0])


@cpu_only
def test_bond_energy_at_break_is_the_spring_energy(arch):
    sim, energy = break_pair(arch, 1.0)
    k, rest = sim.scene.material.bond_stiffness_n_m, 0.04
    # the attachment points sit at the bond's midpoint, so the gap is the bond's elongation
    expected = 0.5 * k * (BREAK_STRAIN * rest) ** 2
    assert energy == pytest.approx(expected, rel=0.02)  # one step of overshoot at most
    assert sim.summary()["debris_shed"] == 0  # 1 J is far above the ~1e-4 J each element gets


@cpu_only
@pytest.mark.parametrize("factor, pieces", [(0.9, 10), (1.1, 0)])
def test_shedding_starts_at_the_threshold(arch, factor, pieces):
    share = 0.5 * 0.5 * 1e6 * (BREAK_STRAIN * 0.04) ** 2  # each element gets half the bond's energy
    sim, _ = break_pair(arch, factor * share)
    s = sim.summary()
    assert s["debris_shed"] == pieces and s["debris_events"] == pieces // 5
    d = sim.debris.to_numpy()
    assert sorted(set(d["owner"].tolist())) == ([0, 1] if pieces else [])


def wall_debris(arch, overrides=(), frames=6):
    sim = make_sim(SCENES / "tiny_wall.toml", arch, ["debris.enabled=true", *overrides])
    for _ in range(frames):
        sim.step_frame()
    return sim


def test_sizes_follow_rosin_rammler():
    shape, frac = 1.5, 0.3
    sim = wall_debris("cpu", ["debris.energy_threshold_j=0.01", "debris.pieces_per_event=24",
                              "debris.size_energy_exponent=0.0", f"debris.rosin_rammler_shape={shape}",
                              f"debris.characteristic_size_fraction={frac}", "debris.min_size_fraction=0.001",
                              "debris.max_pieces=20000"], frames=12)
    sizes = sim.debris.to_numpy()["scale"]  # size / element diameter
    assert len(sizes) > 1500
    for d in (0.5 * frac, frac, 2.0 * frac):  # the empirical CDF against P(size < d)
        assert np.mean(sizes < d) == pytest.approx(rosin_rammler_cdf(d, frac, shape), abs=0.04)
    assert sizes.max() <= 1.0


@cpu_only
def test_more_energy_gives_finer_debris(arch):
    # the pair's elements each get the same known energy E; d_c = 0.3 x 2r x (E_th / E), and the
    # random draws depend only on (seed, element, event, piece): sizes scale with the threshold
    share = 0.5 * 0.5 * 1e6 * (BREAK_STRAIN * 0.04) ** 2
    unclamped = ["debris.min_size_fraction=1e-4"]
    big = break_pair(arch, 0.2 * share, unclamped)[0].debris.to_numpy()
    small = break_pair(arch, 0.1 * share, unclamped)[0].debris.to_numpy()
    np.testing.assert_array_equal(big["owner"], small["owner"])
    np.testing.assert_allclose(small["scale"], 0.5 * big["scale"], rtol=tol(arch, 1e-9, 1e-5))
    assert 1e-4 < small["scale"].min() and big["scale"].max() < 1.0  # unclamped, so the ratio is exact


@pytest.mark.slow
def test_debris_do_not_change_the_elements():
    off = wall_debris("cpu", ["debris.enabled=false"])
    on = wall_debris("cpu", [])
    assert on.summary()["debris_shed"] > 0 and off.summary()["debris_shed"] == 0
    np.testing.assert_array_equal(on.state.elem_pos.to_numpy(), off.state.elem_pos.to_numpy())


def test_same_seed_same_debris():
    a, b = wall_debris("cpu"), wall_debris("cpu")
    da, db = a.debris.to_numpy(), b.debris.to_numpy()
    assert len(da["pos"]) > 0
    np.testing.assert_array_equal(da["pos"], db["pos"])
    np.testing.assert_array_equal(da["scale"], db["scale"])


# --- motion -------------------------------------------------------------------------------------
def falling(arch):
    # dt under the stability bound of the sphere on the floor (debris themselves step at 1 ms)
    sim = make_sim(SCENES / "falling_sphere.toml", arch, ["debris.enabled=true", "floor.enabled=true",
                                                          "floor.height_m=0.5", "debris.restitution=0.5",
                                                          "sim.dt_s=2.5e-4"])
    return sim


@cpu_only
def test_debris_fly_ballistically(arch):
    sim = falling(arch)
    x0, v0 = np.array([0.0, 1.8, 0.0]), np.array([0.4, 1.5, -0.3])
    slot = sim.debris.spawn(x0, v0, scale=0.2)
    for _ in range(20):  # 0.2 s: still well above the floor
        sim.step_frame()
    t = sim.time_s
    expected = x0 + v0 * t + 0.5 * np.array([0.0, -G, 0.0]) * t * t
    np.testing.assert_allclose(sim.debris.pos.to_numpy()[slot], expected, atol=tol(arch, 1e-9, 2e-5))
    np.testing.assert_allclose(sim.debris.vel.to_numpy()[slot], v0 + np.array([0, -G, 0]) * t,
                               atol=tol(arch, 1e-9, 2e-5))


@cpu_only
def test_debris_bounce_then_rest_on_the_floor(arch):
    sim = falling(arch)
    floor, scale, e = 0.5, 0.2, 0.5
    rc = CONTACT_RADIUS * sim.model.elem_radius * scale  # the piece's floor contact radius
    h0 = 0.8
    slot = sim.debris.spawn([0.0, floor + rc + h0, 0.0], [0.3, 0.0, 0.0], scale=scale)
    heights = []
    for _ in range(300):
        sim.step_frame()
        heights.append(sim.debris.pos.to_numpy()[slot][1] - floor - rc)
    heights = np.array(heights)
    # apex after the first bounce: restitution e on the speed gives e^2 on the height
    first = np.argmax(heights[1:] - heights[:-1] > 0)  # frames until it goes up again
    apex = heights[first:].max()
    assert apex == pytest.approx(e * e * h0, rel=0.03)
    # after 3 s it lies on the floor, at rest
    assert sim.debris.resting.to_numpy()[slot] == 1
    assert heights[-1] == pytest.approx(0.0, abs=1e-6)
    assert np.abs(sim.debris.vel.to_numpy()[slot]).max() == 0.0


# --- cost when off ------------------------------------------------------------------------------
def _launches_per_3_frames(monkeypatch, debris: str) -> dict:
    """Every Taichi kernel launched in 3 frames after the first (which compiles), by kernel name:
    each call of a kernel from Python is one launch (the kernels' own loops are not launches)."""
    import collections
    from taichi.lang import kernel_impl
    sim = Simulation.from_scene(load_scene(SCENES / "tiny_wall.toml", ["debris.enabled=" + debris]), arch="cpu")
    sim.step_frame()
    launches, call = collections.Counter(), kernel_impl.Kernel.__call__

    def counted(kernel, *args, **kwargs):
        launches[kernel.func.__name__] += 1
        return call(kernel, *args, **kwargs)

    with monkeypatch.context() as patch:
        patch.setattr(kernel_impl.Kernel, "__call__", counted)
        for _ in range(3):
            sim.step_frame()
    return {"launches": dict(launches), "steps": sim.state.steps}


def test_debris_off_launch_no_kernel(monkeypatch):
    off, on = _launches_per_3_frames(monkeypatch, "false"), _launches_per_3_frames(monkeypatch, "true")
    per_3_frames = 3 * load_scene(SCENES / "tiny_wall.toml").steps_per_frame
    # debris off: exactly one step-loop launch per frame (the 120-element wall steps serially, a
    # frame's steps in one launch), nothing else at all; and as many steps as the frames need
    assert off["launches"] == {"_steps_serial": 3} and off["steps"] == 4 * per_3_frames // 3
    # debris on: the same, plus one debris kernel launch per frame
    assert on["launches"]["_steps_serial"] == 3 and on["launches"]["_advance"] == 3
