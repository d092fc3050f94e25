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
    "precompile",  # compiles the kernels of the layers below, one process per core
    "envs",
    "viz",  # traces and the live viewer read the env through its public API (see below)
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


def _public_api() -> set[str]:
    """`hap_gym.envs.bookshelf.PUBLIC_API`, read from the source (no import needed)."""
    tree = ast.parse((PKG / "envs" / "bookshelf.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "PUBLIC_API" for t in node.targets
        ):
            return set(ast.literal_eval(node.value))
    raise AssertionError("hap_gym/envs/bookshelf.py defines no PUBLIC_API")


def _env_reads(path: Path) -> list[tuple[int, str]]:
    """(line, attribute) of every attribute a module reads off an env object: `x.unwrapped.a`,
    and `a` read off a name or `self.<name>` bound to an env (a parameter called `env`, or
    anything assigned from `.unwrapped` or from such a name)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    env_names: set[str] = set()  # bare names and "self.<attr>" keys

    def key(node: ast.AST) -> str | None:
        if isinstance(node, ast.Name):
            return node.id
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            return f"{node.value.id}.{node.attr}"
        return None

    def env_like(node: ast.AST) -> bool:
        if isinstance(node, ast.Attribute) and node.attr == "unwrapped":
            return True
        k = key(node)
        return k is not None and k in env_names

    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            env_names.update(a.arg for a in node.args.args if a.arg == "env")
    changed = True
    while changed:  # aliases of aliases
        changed = False
        for node in ast.walk(tree):
            if isinstance(node, ast.Assign) and env_like(node.value):
                for t in node.targets:
                    k = key(t)
                    if k is not None and k not in env_names:
                        env_names.add(k)
                        changed = True
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and env_like(node.value):
            out.append((node.lineno, node.attr))
    return out


def test_viz_reads_only_the_envs_public_api():
    """viz sits above envs and draws from what the env makes public (`PUBLIC_API`: the spaces,
    `view`, `last_trajectory`, ...): reading its world, episode or decomposition objects is an
    attribute dependency that the import graph alone does not show."""
    public = _public_api()
    bad = []
    for p in sorted((PKG / "viz").glob("*.py")):
        for line, attr in _env_reads(p):
            if attr not in public:
                bad.append(f"{p.relative_to(PKG.parent)}:{line}: reads env.{attr}")
    assert not bad, "\n".join(bad)


def test_env_read_check_catches_a_private_read(tmp_path):
    """The check itself can fail: a tracer that reads the env's world, directly or by alias."""
    src = tmp_path / "tracer.py"
    src.write_text(
        "class T:\n"
        "    def __init__(self, env):\n"
        "        self.u = env.unwrapped\n"
        "        self.view = env.unwrapped.view\n"
        "    def draw(self):\n"
        "        return self.u.world, self.u.last_trajectory\n"
    )
    reads = {attr for _, attr in _env_reads(src)}
    assert reads == {"unwrapped", "view", "world", "last_trajectory"}
    assert "world" not in _public_api() and "view" in _public_api()
