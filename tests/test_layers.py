"""The package's layers import one way: maths -> robot -> tasks -> config -> engine -> views -> the top level, and no
module imports another that imports it back (read from the source: nothing is imported)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "segmented_arm_env"
LAYERS = {"maths": 0, "robot": 1, "tasks": 2, "config": 3, "engine": 4, "views": 5, "__init__": 6, "bench": 7}


def _modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if package else parts)] = (path, package)
    return out


def _imports() -> dict[str, set[str]]:
    """Every module's imports of the package's own modules (those inside functions too)."""
    modules, edges = _modules(), {}
    for name, (path, package) in modules.items():
        here = name if package else name.rsplit(".", 1)[0]
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = here.split(".")[: len(here.split(".")) - node.level + 1] if node.level else []
                mod = ".".join(base + ([node.module] if node.module else []))
                subs = [f"{mod}.{a.name}" for a in node.names]
                names = [s for s in subs if s in modules]
                if len(names) < len(subs):
                    names.append(mod)
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            found |= {m for m in names if m in modules and m != name}
        edges[name] = found
    return edges


def _layer(module: str) -> tuple[int, str]:
    parts = module.split(".")
    room = "__init__" if len(parts) == 1 else parts[1]
    return LAYERS[room], room


def test_every_module_has_a_layer():
    assert all(_layer(m)[1] in LAYERS for m in _modules())


def test_imports_go_down_the_layers():
    upward = []
    for a, targets in _imports().items():
        for b in targets:
            (la, ra), (lb, rb) = _layer(a), _layer(b)
            if lb > la or (lb == la and ra != rb):
                upward.append(f"{a} -> {b}")
    assert not upward, upward


def test_no_import_cycles():
    edges, state, cycles = _imports(), {}, []

    def visit(module: str, path: list[str]) -> None:
        state[module] = "open"
        for target in sorted(edges[module]):
            if state.get(target) == "open":
                cycles.append(path[path.index(target):] + [target])
            elif target not in state:
                visit(target, [*path, target])
        state[module] = "done"

    for module in sorted(edges):
        if module not in state:
            visit(module, [module])
    assert not cycles, cycles
