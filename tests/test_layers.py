"""The layers as the README draws them: diagrams -> observations -> models -> actions, no cycles."""

import ast
from pathlib import Path

from tests.helpers import ROOT

PACKAGES = ("diagrams", "models", "training", "sdf")


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports, at its top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found.add(node.module)
    return found


def _modules() -> dict[str, set[str]]:
    """Our modules by dotted name, each with the modules it imports."""
    modules = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            modules[name] = _imports(path)
    return modules


def test_diagrams_import_no_torch_and_models_no_drake():
    for name, imported in _modules().items():
        roots = {module.split(".")[0] for module in imported}
        if name.startswith("diagrams"):
            assert not roots & {"torch", "stable_baselines3", "models", "training"}, name
        if name.startswith("models"):
            assert not roots & {"pydrake", "diagrams", "training"}, name


def test_our_modules_import_one_another_without_cycles():
    modules = _modules()
    edges = {
        name: {m for m in imported if m in modules and m != name and not name.startswith(m + ".")}
        for name, imported in modules.items()
    }
    state: dict[str, str] = {}

    def visit(name: str, path: list[str]) -> None:
        state[name] = "open"
        for child in sorted(edges[name]):
            assert state.get(child) != "open", " -> ".join([*path, name, child])
            if child not in state:
                visit(child, [*path, name])
        state[name] = "done"

    for name in sorted(modules):
        if name not in state:
            visit(name, [])


# training's layers, lowest first: a subpackage imports only those below it (and itself), and
# training.files; no subpackage imports a command (the modules at training's top level).
TRAINING_LAYERS = {"settings": 0, "runs": 1, "learning": 2, "results": 2}


def test_training_subpackages_import_only_the_layers_below_them():
    modules = _modules()
    packages = {n.split(".")[1] for n in modules if n.startswith("training.") and n.count(".") > 1}
    top = {n for n in modules if n.startswith("training.") and n.count(".") == 1}
    commands = top - {f"training.{p}" for p in packages} - {"training.files"}
    assert packages == set(TRAINING_LAYERS)  # a new subpackage takes its place here
    for name, imported in modules.items():
        parts = name.split(".")
        if parts[0] != "training" or len(parts) < 3:
            continue
        for module in imported & set(modules):
            assert module not in commands, f"{name} imports the command {module}"
            used = module.split(".")
            if used[0] == "training" and len(used) > 2 and used[1] != parts[1]:  # another layer
                assert TRAINING_LAYERS[used[1]] < TRAINING_LAYERS[parts[1]], f"{name} -> {module}"
