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
