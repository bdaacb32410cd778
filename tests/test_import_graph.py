"""The layout's rules, checked on the source: imports run downhill (stages never import the app on
top of them), the shared contracts live on the ground floor, and module-level imports form no circle."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "nvp_hri"

#: The top floor: the command line (``nvp_hri.cli`` and the per-stage command modules it registers)
#: and the bench, which may import the app; the app may import every stage; no stage imports either.
TOP_FLOOR = ("nvp_hri.cli", "nvp_hri.bench", "nvp_hri.app")


def _is_command_module(name: str) -> bool:
    return name.endswith((".cli", "_cli"))


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(name: str, path: Path, top_level_only: bool) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("nvp_hri"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("nvp_hri"):
                found.add(target)
                found.update(f"{target}.{a.name}" for a in node.names)
    return found


def test_stages_do_not_import_the_app_or_the_bench():
    mods = _modules()
    uphill = {}
    for name, path in mods.items():
        if name.startswith(TOP_FLOOR) or _is_command_module(name):
            continue
        above = {i for i in _imports(name, path, False) if i.startswith(TOP_FLOOR)}
        if above:
            uphill[name] = sorted(above)
    assert not uphill, f"stages importing the app, the bench or the CLI: {uphill}"


def test_the_app_does_not_import_the_bench_or_the_cli():
    mods = _modules()
    for name, path in mods.items():
        if name.startswith("nvp_hri.app"):
            bad = {i for i in _imports(name, path, False) if i.startswith(("nvp_hri.bench", "nvp_hri.cli"))}
            assert not bad, f"{name} imports {sorted(bad)}"


def test_the_bench_uses_only_public_names():
    """The bench builds on the stages' and the app's public APIs: no ``_private`` name imported from
    them, no ``obj._private`` attribute used."""
    mods = _modules()
    for name, path in mods.items():
        if not name.startswith("nvp_hri.bench"):
            continue
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.level > 1 or (node.module or "").startswith("nvp_hri")):
                private = [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
                assert not private, f"{name}:{node.lineno} imports {private} from {node.module}"
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                    and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))):
                raise AssertionError(f"{name}:{node.lineno} uses the private {node.attr}")


def test_the_action_language_and_robot_state_are_shared_contracts():
    """Safety and the robots read plans and robot states from the ground floor, not from planning."""
    mods = _modules()
    for name, path in mods.items():
        if name.startswith(("nvp_hri.safety", "nvp_hri.robots")):
            bad = {i for i in _imports(name, path, False) if i.startswith("nvp_hri.planning")}
            assert not bad, f"{name} imports {sorted(bad)}"


def test_module_level_imports_form_no_circle():
    mods = _modules()
    graph = {name: {i for i in _imports(name, path, True) if i in mods and i != name} for name, path in mods.items()}
    # A package's __init__ importing its own submodules is how packages are made, not a circle.
    for name in graph:
        graph[name] = {t for t in graph[name] if not t.startswith(name + ".")}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                cycle = visit(m)
                if cycle:
                    return cycle
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            cycle = visit(n)
            assert cycle is None, " -> ".join(cycle)
