"""The package's layering: no import cycles (imports inside functions included), no private
name imported across modules, and each folder importing only the layers below it."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "hap_gym"

# lowest first; a module may import its own layer and those before it
LAYERS = [
    "util",
    "config",
    "kinematics",
    "scene",
    "motion",
    "sequencing",
    "hap",
    "viz",
    "envs",
    "learning",  # policy networks, features, checkpoints (no expert, no training loop)
    "agents",
    "runner",  # the one episode loop and summary of episodes
    "training",  # imitation and RL loops that need the expert agents
    "rollout",
    "experiments",
    "bench",
    "cli",  # one module per command; `cli.inputs` checks their arguments and input files
    "__main__",
]


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The package module an import of `name` loads (a name inside a module: that module)."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(path: Path, modules: dict[str, Path]) -> list[tuple[str, int, list[str]]]:
    """(imported module, line, imported names) for every import in the file, at any depth."""
    out = []
    me = _module_name(path)
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("hap_gym"):
                    out.append((a.name, node.lineno, []))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = me.split(".")
                if path.name != "__init__.py":
                    base = base[:-1]
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("hap_gym"):
                continue
            names = [a.name for a in node.names]
            for n in names:  # `from hap_gym.x import y` where y is a submodule imports it
                if f"{mod}.{n}" in modules:
                    out.append((f"{mod}.{n}", node.lineno, []))
            out.append((mod, node.lineno, names))
    return [(r, line, names) for m, line, names in out if (r := _resolve(m, modules))]


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {m: {dep for dep, _, _ in _imports(p, modules) if dep != m} for m, p in modules.items()}


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_no_import_cycles():
    graph = _graph()
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if d == "hap_gym" or m == "hap_gym":
                continue  # the package root registers envs lazily and imports nothing back
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d) :] + [d])
            elif d not in state:
                visit(d, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_cycle_detector_finds_a_cycle(tmp_path, monkeypatch):
    """The detector itself can fail: two modules importing each other inside functions."""
    pkg = tmp_path / "hap_gym"
    (pkg / "a").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a" / "__init__.py").write_text("")
    (pkg / "a" / "x.py").write_text("def f():\n    from hap_gym.a.y import g\n")
    (pkg / "a" / "y.py").write_text("def g():\n    from hap_gym.a import x\n")
    monkeypatch.setattr(sys.modules[__name__], "PKG", pkg)
    graph = _graph()
    assert "hap_gym.a.y" in graph["hap_gym.a.x"] and "hap_gym.a.x" in graph["hap_gym.a.y"]
    with pytest.raises(AssertionError, match="import cycles"):
        test_no_import_cycles()


def test_imports_go_down_the_layers():
    modules = _modules()
    bad = []
    for m, p in modules.items():
        lm = _layer(m)
        if lm not in LAYERS:
            if m != "hap_gym":
                bad.append(f"{m}: folder {lm!r} is not in the layer list")
            continue
        for dep, line, _ in _imports(p, modules):
            ld = _layer(dep)
            if dep == "hap_gym" or ld not in LAYERS:
                continue
            if LAYERS.index(ld) > LAYERS.index(lm):
                bad.append(f"{p.relative_to(PKG.parent)}:{line}: {lm} imports {dep} (above it)")
    assert not bad, "\n".join(bad)


def test_no_private_names_across_modules():
    modules = _modules()
    bad = []
    for m, p in modules.items():
        for dep, line, names in _imports(p, modules):
            if dep == m:
                continue
            for n in names:
                if n.startswith("_") and not n.startswith("__"):
                    bad.append(f"{p.relative_to(PKG.parent)}:{line}: imports {dep}.{n}")
            if dep.rpartition(".")[2].startswith("_"):
                bad.append(f"{p.relative_to(PKG.parent)}:{line}: imports private module {dep}")
    assert not bad, "\n".join(bad)
