"""The folders show the architecture and nothing imports upward: the engine (sim/) never imports the
front ends (app/); inside each, a layer imports only the layers below it (siblings stay apart)."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# rank of each part; a part may import parts of lower rank only (and itself)
SIM = {"scene": 0, "vulkan_layer": 0, "runtime": 1, "build": 2, "fracture": 3, "step": 3, "measure": 3, "simulation": 4, "grouping": 4,
       "__init__": 5}
APP = {"render": 0, "export": 1, "sandbox": 2, "commands": 3, "cli": 4, "__main__": 4, "__init__": 4}


def part(package: str, path: Path) -> str:
    rel = path.relative_to(ROOT / package).with_suffix("")
    return rel.parts[0]


def imported_parts(path: Path):
    """(package, part) of every sim./app. import in a file, e.g. ('sim', 'build')."""
    for node in ast.walk(ast.parse(path.read_text())):
        names = [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else \
            [a.name for a in node.names] if isinstance(node, ast.Import) else []
        for name in names:
            bits = name.split(".")
            if bits[0] in ("sim", "app"):
                yield bits[0], bits[1] if len(bits) > 1 else "__init__"


@pytest.mark.parametrize("package, ranks", [("sim", SIM), ("app", APP)])
def test_nothing_imports_upward(package, ranks):
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        mine = part(package, path)
        for pkg, theirs in imported_parts(path):
            if package == "sim" and pkg == "app":
                bad.append(f"{path.relative_to(ROOT)} imports app.{theirs}: the engine never imports the app")
            elif pkg == package and theirs != mine and ranks[theirs] >= ranks[mine]:
                bad.append(f"{path.relative_to(ROOT)} ({mine}) imports {pkg}.{theirs}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("folder", ["sim/scene", "sim/build", "sim/fracture", "sim/step", "sim/measure",
                                    "app/commands", "app/render", "app/sandbox", "app/export"])
def test_each_folder_says_what_lives_there(folder):
    doc = ast.get_docstring(ast.parse((ROOT / folder / "__init__.py").read_text()))
    assert doc and 1 <= len(doc.strip().splitlines()) <= 2


def test_test_tooling_is_out_of_the_package():
    assert not list((ROOT / "app").rglob("xdriver.py")) and (ROOT / "tests" / "tools" / "xdriver.py").exists()
