"""The README's Python API example runs as written: it is the API's contract in the shortest form a
user copies (one of its lines raised on the automatic time step until it was run here). Only its
length changes: 3 frames instead of the scene's 99."""
import re

from conftest import ROOT


def readme_block(heading: str) -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split(f"## {heading}\n", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_python_api_example_runs(monkeypatch, capsys):
    code = readme_block("Python API")
    assert '["sim.seed=2"]' in code and "for _ in range(scene.sim.frames):" in code
    code = code.replace('["sim.seed=2"]', '["sim.seed=2", "sim.frames=3"]')
    monkeypatch.chdir(ROOT)
    exec(compile(code, "README.md (Python API)", "exec"), {})
    printed = re.search(r"^([0-9.e-]+) (\d+)$", capsys.readouterr().out, re.M)  # print(sim.dt, steps per frame)
    assert printed and 0.0 < float(printed.group(1)) < 1e-3 and int(printed.group(2)) >= 1
