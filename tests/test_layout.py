"""The architecture the folders promise: layers import only downward, no cycles, a light package."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# "agents" is the folder's name, never an import name: the folder is the package swarm_env.agents.
PROJECT = ("swarm_env", "agents", "train", "eval")

ENV = {"swarm_env", "swarm_env.physics", "swarm_env.vision"}
AGENTS = "swarm_env.agents"
# Each layer may import from itself and the layers listed for it (plus stdlib/third party).
# agents/ (the package swarm_env.agents) has three rooms: controllers act, training learns (and
# defines the run folders it writes), evaluation reads run folders and reports; the package itself
# holds no module. The command lines swarm-train and swarm-eval live in their rooms (training.cli,
# evaluation.cli): each uses only its own room and those below it.
ALLOWED = {
    "swarm_env.physics": {"swarm_env.physics"},
    "swarm_env.vision": {"swarm_env.vision"},
    "swarm_env": ENV,
    AGENTS: {AGENTS},
    f"{AGENTS}.controllers": ENV | {f"{AGENTS}.controllers"},
    f"{AGENTS}.training": ENV | {f"{AGENTS}.controllers", f"{AGENTS}.training"},
    f"{AGENTS}.evaluation": ENV | {f"{AGENTS}.controllers", f"{AGENTS}.training", f"{AGENTS}.evaluation"},
}


def module_name(path: Path) -> str:
    """The import name of a project file: agents/x.py is swarm_env.agents.x (README, "Layout")."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    if parts[0] == "agents":
        parts = ("swarm_env", *parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules() -> dict[str, Path]:
    files = [ROOT / "train.py", ROOT / "eval.py"]
    for package in ("swarm_env", "agents"):
        files += sorted((ROOT / package).rglob("*.py"))  # rglob does not follow the swarm_env/agents link
    return {module_name(f): f for f in files}


MODULES = project_modules()


def _is_type_checking(node: ast.AST) -> bool:
    test = getattr(node, "test", None)
    return isinstance(node, ast.If) and (
        (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _statements(tree: ast.AST):
    """Every node of the tree, inside functions too, except under ``if TYPE_CHECKING:`` (it
    does not run)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        if _is_type_checking(node):
            stack.extend(node.orelse)
            continue
        stack.extend(ast.iter_child_nodes(node))


def imported(tree: ast.AST) -> set[str]:
    """Project modules named by the import statements anywhere in the module: a function-level
    import runs as soon as the function does, so it counts as much as a module-level one."""
    names = set()
    for node in _statements(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            # "from package import submodule" imports the submodule, "from module import name" the module
            for alias in node.names:
                qualified = f"{node.module}.{alias.name}"
                names.add(qualified if qualified in MODULES else node.module)
    return {n for n in names if n.split(".")[0] in PROJECT}


def layer(module: str) -> str | None:
    for prefix in sorted(ALLOWED, key=len, reverse=True):
        if module == prefix or module.startswith(prefix + "."):
            return prefix
    return None


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_only_downward(module):
    own = layer(module)
    if own is None:  # train.py, eval.py: the top, may import anything
        return
    tree = ast.parse(MODULES[module].read_text())
    for name in imported(tree):
        target = layer(name)
        assert name.split(".")[0] not in ("train", "eval"), f"{module} imports the CLI {name}"
        assert name.split(".")[0] != "agents", f"{module} imports {name}: the package is {AGENTS}"
        assert target is None or target in ALLOWED[own], f"{module} (layer {own}) imports {name} (layer {target})"


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    graph = {}
    for name, path in modules.items():
        targets = imported(ast.parse(path.read_text()))
        graph[name] = {t for t in targets if t in modules and t != name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of the graph as a path [a, b, ..., a], or None."""
    state: dict[str, int] = {}

    def visit(node, stack):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt, stack + [nxt])
                if cycle:
                    return cycle
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node, [node])
            if cycle:
                return cycle
    return None


def test_no_import_cycles():
    cycle = find_cycle(import_graph(MODULES))
    assert cycle is None, f"import cycle (function-level imports count): {' -> '.join(cycle)}"


def test_function_level_import_closes_a_cycle(tmp_path):
    """The cycle check sees an import inside a function, and ignores a TYPE_CHECKING one."""
    (tmp_path / "a.py").write_text("import b\n")
    (tmp_path / "b.py").write_text("def f():\n    from a import x\n")
    (tmp_path / "c.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import d\n")
    (tmp_path / "d.py").write_text("import c\n")
    modules = {name: tmp_path / f"{name}.py" for name in "abcd"}
    graph = {n: {t for t in _names(p) if t in modules and t != n} for n, p in modules.items()}
    assert find_cycle(graph) == ["a", "b", "a"]
    del graph["b"], graph["a"]
    assert find_cycle(graph) is None


def _names(path: Path) -> set[str]:
    """Every module name an import statement of path names (no project filter)."""
    names = set()
    for node in _statements(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_agents_modules_live_in_rooms():
    loose = [m for m in MODULES if layer(m) == AGENTS and m != AGENTS]
    assert not loose, f"modules outside agents' rooms (controllers, training, evaluation): {loose}"


def test_import_swarm_env_is_light():
    code = ("import sys, swarm_env, gymnasium as gym; spec = gym.spec('SwarmHand-v0'); "
            "heavy = [m for m in ('numba', 'cv2', 'torch', 'stable_baselines3', 'swarm_env.agents') if m in sys.modules]; "
            "print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "", f"import swarm_env loaded {out.stdout.strip()}"


def test_agents_folder_is_swarm_env_agents():
    """The checkout reaches agents/ as swarm_env.agents through the link swarm_env/agents, and the
    name agents itself (another project's, e.g. the OpenAI Agents SDK's) is refused, even from the
    repository's root folder where the folder lies on sys.path."""
    link = ROOT / "swarm_env" / "agents"
    assert link.is_symlink() and link.resolve() == (ROOT / "agents").resolve()
    code = ("import swarm_env.agents.controllers.baselines as b; print(b.__file__)\n"
            "try:\n    import agents\nexcept ImportError as err:\n    print(err)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    path, refusal = out.stdout.splitlines()
    assert Path(path).resolve() == ROOT / "agents" / "controllers" / "baselines.py"
    assert "import it by that name" in refusal
