"""`shatterbox app`: open the interactive sandbox on a scene (app/sandbox/)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from app.sandbox.sandbox import Sandbox


def app_command(args) -> int:
    """`shatterbox app [SCENE] [--map IMG] [--arch ...]`."""
    from sim.scene.file import load_scene
    from app.commands.run import apply_cli_overrides
    scene_path = args.scene or "scenes/default.toml"
    overrides = apply_cli_overrides(args)
    scene = load_scene(scene_path, overrides)
    box = Sandbox(scene, size=tuple(args.size), out_dir=args.out_dir, paused=args.paused,
                  status_file=args.status_file, maps_dir=args.maps_dir,
                  autosave=Path(args.out_dir) / "painted_map.png", exports=args.export)
    code = box.run()
    # Everything is written and closed by now. Tearing down GGUI with two windows (the shown one
    # and the recording one) segfaults in Taichi 1.7, so leave without running destructors.
    sys.stdout.flush()
    sys.stderr.flush()
    getattr(args, "stdout", sys.stdout).flush()
    os._exit(code)
