"""What every benchmark writes: the machine it ran on, and its JSON under bench/results/."""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


# AMD's x86 families and the models where a core generation starts (the usual ranges; a few
# laptop and embedded parts differ). The same "AMD EPYC" name has been Zen 2 on some days here and
# Zen 3 on others, ~1.5x apart in speed and unlike in what vectorising gains, so every result
# names the core it ran on
AMD_CORES = {23: ((0x00, "Zen"), (0x08, "Zen+"), (0x30, "Zen 2")),
             25: ((0x00, "Zen 3"), (0x10, "Zen 4"), (0x20, "Zen 3"), (0x60, "Zen 4")),
             26: ((0x00, "Zen 5"),)}


def cpu_model(cpuinfo: str | None = None) -> str:
    """The CPU's model name from /proc/cpuinfo, with family, model and (AMD) core generation:
    "AMD EPYC, family 23 model 49 (Zen 2)"; "" where /proc/cpuinfo is absent."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return ""
    fields = {}
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())  # the first processor's
    name = fields.get("model name", "")
    try:
        family, model = int(fields["cpu family"]), int(fields["model"])
    except (KeyError, ValueError):
        return name
    core = ""
    if fields.get("vendor_id") == "AuthenticAMD" and family in AMD_CORES:
        core = [label for start, label in AMD_CORES[family] if model >= start][-1]
    return f"{name}, family {family} model {model}" + (f" ({core})" if core else "")


def machine() -> str:
    cpu = cpu_model()
    return f"{platform.processor() or platform.machine()}, {platform.system()}" + (f", {cpu}" if cpu else "")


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
