"""The dependency rule: one cantools import, one place that builds buses, nothing imports bench."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def imports(package: str) -> dict[Path, set[str]]:
    found = {}
    for path in (ROOT / package).rglob("*.py"):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module:
                names.add(node.module)
        found[path.relative_to(ROOT)] = names
    return found


def test_only_the_codec_imports_cantools() -> None:
    users = {path for package in ("bench", "drivers", "plant_emulator") for path, names in imports(package).items()
             if any(n == "cantools" or n.startswith("cantools.") for n in names)}
    assert users == {Path("drivers/protocol.py")}


def test_only_transport_constructs_buses() -> None:
    for package in ("bench", "drivers", "plant_emulator"):
        for path in (ROOT / package).rglob("*.py"):
            text = path.read_text()
            if path.name != "transport.py":
                assert "can.Bus(" not in text and "VirtualBus(" not in text, path


def test_layering() -> None:
    for package in ("drivers", "plant_emulator"):
        for path, names in imports(package).items():
            assert not any(n == "bench" or n.startswith("bench.") for n in names), path
    for path, names in imports("drivers").items():
        assert not any(n.startswith("plant_emulator") for n in names), path
    users = {path for path, names in imports("bench").items() if any(n.startswith("plant_emulator") for n in names)}
    # calibrate.py and targets.py write presets and montecarlo.py draws them: they need the preset schema, as the runner does;
    # parallel.py compiles the plant once (numba cache) before its workers start; loader.py evaluates the campaign's
    # load model (plant_emulator.loads: pure functions) to command a load simulator on a rig
    assert users <= {Path("bench/station.py"), Path("bench/runner.py"), Path("bench/config.py"), Path("bench/cli.py"),
                     Path("bench/calibrate.py"), Path("bench/targets.py"), Path("bench/montecarlo.py"), Path("bench/parallel.py"),
                     Path("bench/loader.py")}


def test_every_module_says_what_it_is_for() -> None:
    for package in ("bench", "drivers", "plant_emulator", "dbc"):
        for path in (ROOT / package).rglob("*.py"):
            if path.name in ("__main__.py",):
                continue
            tree = ast.parse(path.read_text())
            if path.name == "__init__.py" and not tree.body:
                continue
            assert ast.get_docstring(tree), f"{path} has no module docstring"


def test_drive_state_codes_come_from_one_table() -> None:
    """A state's code is DRIVE_STATE_CODES's (bench.loop.drive_state_code), never a position looked up in a sequence."""
    for package in ("bench", "drivers", "plant_emulator"):
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Attribute) and node.attr == "index" and isinstance(node.value, ast.Name):
                    assert node.value.id not in ("DRIVE_STATES", "State"), f"{path}:{node.lineno}: use drive_state_code"
