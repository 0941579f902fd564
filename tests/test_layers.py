"""Every import points down: the layers of docs/architecture.md, read from the source.

Each module's imports (function-level ones included) are parsed and mapped to the layer
they belong to; a module may import only from its own layer and the layers it is allowed
to use. Only the command line imports click, and nothing imports the command line but the
``python -m rover_hil`` entry point.
"""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocol", "firmware_sim", "rover_hil")

# Layer of a module, by the longest matching prefix of its dotted name.
LAYERS = {
    "rover_hil.units": "units",
    "rover_hil.checks": "units",  # checks on values read from files: imports nothing
    "rover_hil.fault_catalog": "fault_catalog",
    "rover_hil.outputs": "outputs",
    "protocol": "protocol",
    "rover_hil.link": "link",
    "rover_hil.wheel": "wheel",
    "rover_hil.plant.channel": "plant.channel",
    "rover_hil.plant": "plant",
    "firmware_sim": "firmware_sim",
    "rover_hil.host": "host",
    "rover_hil.discrepancy": "discrepancy",
    "rover_hil.reports": "reports",
    "rover_hil.scenarios": "scenarios",
    "rover_hil.campaign": "campaign",
    "rover_hil.cli": "cli",
    "rover_hil.__main__": "entry point",
    "rover_hil": "rover_hil",  # the package itself: its version
}
# What each layer may import besides itself: everything here is below it.
ALLOWED = {
    "units": set(),
    "fault_catalog": {"units"},
    "outputs": set(),
    "rover_hil": set(),
    "protocol": {"units"},
    "link": {"protocol", "units", "outputs"},
    "wheel": {"units", "outputs"},
    "plant.channel": set(),
    "plant": {"plant.channel", "wheel", "units", "outputs"},
    "firmware_sim": {"protocol", "link", "plant.channel", "fault_catalog", "units", "outputs"},
    "host": {"protocol", "link", "wheel", "units", "outputs"},
    "discrepancy": {"plant", "plant.channel", "firmware_sim", "link", "protocol", "wheel", "units",
                    "outputs"},
    "reports": {"plant", "plant.channel", "wheel", "units", "outputs"},
    "scenarios": {"host", "plant", "plant.channel", "link", "wheel", "protocol", "reports",
                  "fault_catalog", "units", "outputs"},
    "campaign": {"scenarios", "host", "plant", "plant.channel", "firmware_sim", "link", "wheel",
                 "protocol", "reports", "fault_catalog", "units", "outputs", "rover_hil"},
    "cli": {"campaign", "scenarios", "host", "plant", "plant.channel", "firmware_sim", "link", "wheel",
            "discrepancy", "reports", "protocol", "fault_catalog", "units", "rover_hil",
            "outputs"},
    "entry point": {"cli"},
}


def layer_of(module: str) -> str | None:
    for prefix in sorted(LAYERS, key=len, reverse=True):
        if module == prefix or module.startswith(prefix + "."):
            return LAYERS[prefix]
    return None


def _modules():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            yield name, path, parts[-1] == "__init__"


def imports_of(name: str, path: Path, is_package: bool) -> list[tuple[int, str]]:
    """(line, imported module) for every import statement in the file."""
    package = name if is_package else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            # ``from package import module`` imports that module.
            found += [(node.lineno, f"{module}.{alias.name}") if layer_of(f"{module}.{alias.name}")
                      != layer_of(module) else (node.lineno, module) for alias in node.names]
    return found


MODULES = list(_modules())


def test_the_source_tree_is_parsed():
    names = {name for name, _, _ in MODULES}
    assert {"protocol.codec", "rover_hil.link.serial", "firmware_sim.board",
            "rover_hil.plant.channel", "rover_hil.cli"} <= names
    assert all(layer_of(name) is not None for name in names), \
        [name for name in names if layer_of(name) is None]


@pytest.mark.parametrize(("name", "path", "is_package"), MODULES, ids=[m[0] for m in MODULES])
def test_every_import_points_down(name, path, is_package):
    here = layer_of(name)
    upward = []
    for line, module in imports_of(name, path, is_package):
        there = layer_of(module)
        if there is None or there == here:
            continue  # the standard library, third-party packages, the module's own layer
        if there not in ALLOWED[here]:
            upward.append(f"{path.relative_to(ROOT)}:{line} imports {module} ({here} -> {there})")
    assert not upward, "\n".join(upward)


def test_only_the_command_line_imports_click():
    offenders = [f"{path.relative_to(ROOT)}:{line}" for name, path, is_package in MODULES
                 for line, module in imports_of(name, path, is_package)
                 if module.split(".")[0] == "click" and layer_of(name) != "cli"]
    assert not offenders


def test_the_top_level_stays_as_the_design_names_it():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if tracked.returncode != 0:
        pytest.skip("not a git checkout")
    top = {line.split("/")[0] for line in tracked.stdout.splitlines() if not line.startswith(".")}
    assert top <= {"pyproject.toml", "rover_hil", "firmware_sim", "protocol", "tests",
                   "README.md", "docs", "benchmarks", "tools"}, top


def test_every_package_folder_is_a_package():
    """A folder of modules without an ``__init__.py`` is a namespace package, which
    setuptools may or may not ship depending on its settings: every one has one."""
    folders = {path.parent for _, path, _ in MODULES}
    missing = sorted(str(f.relative_to(ROOT)) for f in folders if not (f / "__init__.py").exists())
    assert not missing, missing
