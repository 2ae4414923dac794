"""The architecture the folders promise: layers import only downward, no cycles, a light package."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("swarm_env", "agents", "train", "eval")

# Each layer may import from itself and the layers listed for it (plus stdlib/third party).
ALLOWED = {
    "swarm_env.physics": {"swarm_env.physics"},
    "swarm_env.vision": {"swarm_env.vision"},
    "swarm_env": {"swarm_env", "swarm_env.physics", "swarm_env.vision"},
    "agents": {"swarm_env", "swarm_env.physics", "swarm_env.vision", "agents"},
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules() -> dict[str, Path]:
    files = [ROOT / "train.py", ROOT / "eval.py"]
    for package in ("swarm_env", "agents"):
        files += sorted((ROOT / package).rglob("*.py"))
    return {module_name(f): f for f in files}


MODULES = project_modules()


def imported(tree: ast.AST, top_level_only: bool) -> set[str]:
    """Project modules named by the import statements (at module level only, if asked; the
    ``if TYPE_CHECKING:`` block never counts, it does not run)."""
    names = set()
    nodes = tree.body if top_level_only else ast.walk(tree)
    for node in nodes:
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
    for name in imported(tree, top_level_only=False):
        target = layer(name)
        assert name.split(".")[0] not in ("train", "eval"), f"{module} imports the CLI {name}"
        assert target is None or target in ALLOWED[own], f"{module} (layer {own}) imports {name} (layer {target})"


def test_no_import_cycles():
    graph = {}
    for name, path in MODULES.items():
        targets = imported(ast.parse(path.read_text()), top_level_only=True)
        graph[name] = {t for t in targets if t in MODULES and t != name}
    state: dict[str, int] = {}

    def visit(node, stack):
        state[node] = 1
        for nxt in graph[node]:
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt]
                raise AssertionError(f"import cycle: {' -> '.join(cycle)}")
            if nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for node in graph:
        if node not in state:
            visit(node, [node])


def test_import_swarm_env_is_light():
    code = ("import sys, swarm_env, gymnasium as gym; spec = gym.spec('SwarmHand-v0'); "
            "heavy = [m for m in ('numba', 'cv2', 'torch', 'stable_baselines3', 'agents') if m in sys.modules]; "
            "print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "", f"import swarm_env loaded {out.stdout.strip()}"
