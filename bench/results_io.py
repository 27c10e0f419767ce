"""What every benchmark writes: the machine it ran on, and its JSON under bench/results/."""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> str:
    return f"{platform.processor() or platform.machine()}, {platform.system()}"


def stamped(**data) -> dict:
    """data after the machine (with its core count) and today's date (UTC)."""
    return {"machine": f"{machine()}, {os.cpu_count()} cores", "date": time.strftime("%Y-%m-%d", time.gmtime()), **data}


def mesa_version():
    """The installed Debian mesa-vulkan-drivers (lavapipe) version, None elsewhere: GGUI's results
    on software Vulkan depend on it."""
    import subprocess
    try:
        return subprocess.run(["dpkg-query", "-W", "-f", "${Version}", "mesa-vulkan-drivers"], capture_output=True,
                              text=True).stdout or None
    except OSError:
        return None


def write_results(path, data: dict) -> Path:
    """Write data as indented JSON to path (making its folder) and print it; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1))
    print(json.dumps(data, indent=1))
    return path


def save_results(name: str, data: dict) -> Path:
    """Write bench/results/<name>.json; returns its path."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(data, indent=1))
    return path


def figure(*subplots, **kwargs):
    """A matplotlib figure and axes drawn off screen (Agg): `fig, ax = figure(figsize=(6, 4))`."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    kwargs.setdefault("dpi", 120)
    return plt.subplots(*subplots, **kwargs)


def save_figure(fig, path: Path):
    """Lay out, write (making the folder) and free the figure."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
