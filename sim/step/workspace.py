"""Workspaces: the Taichi fields and compiled kernels of one simulation structure, reused.

Taichi compiles a kernel for the fields it touches, so every new set of fields costs a compile
(seconds per kernel). A `Workspace` holds one set (ModelFields, State, Control, the Solver with its
Scratch, and the Debris once asked for) for a `Structure`: element count, bond capacity, ball
slots, and the compile-time switches. `acquire` hands a simulation a free workspace of its
structure, or makes one; a workspace is free again once its simulation is closed or collected. So
a second simulation with other constants, a reset, or a new scene of the same kind (same element
count; bond counts are rounded up to a capacity so that other seeds and maps fit) starts without
compiling. Workspaces belong to one Taichi runtime: a re-initialised Taichi starts a new pool.
"""
from __future__ import annotations

import gc
import weakref

import taichi as ti

from sim.step.control import Control
from sim.step.model_fields import ModelFields
from sim.step.solver import Solver, Structure
from sim.step.state import State


def bond_capacity(n_bonds: int) -> int:
    """Bond slots for n bonds: the next of 8 steps per power of two (at most 1/8 unused), so
    walls of the same size but another seed or map share a capacity."""
    if n_bonds <= 64:
        return 64
    step = 1 << max(0, n_bonds.bit_length() - 4)
    return -(-n_bonds // step) * step


class Workspace:
    def __init__(self, structure: Structure):
        s = structure
        self.structure = structure
        self.model = ModelFields(s.n_elements, s.bond_capacity, s.position_type)
        self.state = State(s.n_elements, s.bond_capacity, s.n_balls, s.position_type)
        self.control = Control(s.n_elements, s.bond_capacity, s.n_balls)
        self.solver = Solver(s, self.model, self.state, self.control)
        self._debris = {}  # max_pieces -> Debris (allocated and compiled on first use)

    def debris(self, max_pieces: int):
        from sim.step.debris import Debris
        if max_pieces not in self._debris:
            self._debris[max_pieces] = Debris(self.model, self.state, self.control, self.structure.n_elements,
                                              max_pieces, self.structure.floor)
        return self._debris[max_pieces]


class _Pool:
    def __init__(self):
        self.program = None      # the Taichi program the workspaces' fields live in
        self.free: dict[Structure, list[Workspace]] = {}
        self.made = 0            # workspaces made (each one compiled its kernels): tests, benchmarks

    def acquire(self, structure: Structure, owner):
        program = ti.lang.impl.get_runtime().prog
        if program is not self.program:  # Taichi was re-initialised: the old fields are gone
            self.program, self.free = program, {}
        spare = self.free.get(structure)
        if not spare:
            gc.collect()  # a finished simulation in a reference cycle gives its workspace back
            spare = self.free.get(structure)
        if spare:
            ws = spare.pop()
        else:
            ws = Workspace(structure)
            self.made += 1
        return ws, weakref.finalize(owner, self._release, program, ws)

    def _release(self, program, ws: Workspace):
        if program is self.program:
            self.free.setdefault(ws.structure, []).append(ws)


POOL = _Pool()


def acquire(structure: Structure, owner):
    """(workspace, release) for `owner` (a Simulation): the workspace is the owner's until it is
    garbage-collected or `release()` is called."""
    return POOL.acquire(structure, owner)
