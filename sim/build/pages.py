"""Large numpy arrays on ordinary (4 KiB) pages while a wall is built.

numpy asks the kernel for transparent huge pages on every large array (madvise). Where the kernel
compacts memory to find one (Debian's default, defrag=madvise), the first touch of fresh memory
stalls: on this machine 1.5 GB of new arrays took 5-7 s against 0.8 s on ordinary pages, and the
10^5-element wall's stability bound (the stiffness assembly's temporaries) 10-11 s against 5 s.
A build allocates most of its memory once, so it gains nothing from huge pages afterwards.
"""
from __future__ import annotations

import contextlib

import numpy as np


def _hugepage_switch():
    core = getattr(np, "_core", None)
    return getattr(getattr(core, "multiarray", None), "_set_madvise_hugepage", None)


@contextlib.contextmanager
def small_pages():
    """A context (or decorator) in which numpy does not ask for huge pages; the setting before it
    comes back after."""
    switch = _hugepage_switch()
    if switch is None:  # a numpy without the switch
        yield
        return
    before = switch(False)
    try:
        yield
    finally:
        switch(before)
