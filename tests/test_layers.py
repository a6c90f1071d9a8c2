"""The package's layers: rules ← envs, policies ← evaluation ← analysis ← grading ← training ← report, cli.

Every import between the package's own modules is read from the source (the
module-level ones and those inside functions alike): a module may import only
its own layer or a lower one, and the module-level imports form no cycle.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import dogsheep_marl

PACKAGE = Path(dogsheep_marl.__file__).resolve().parent
# The lowest layer first; a module's layer is that of the longest prefix listed.
LAYERS = [
    ("dogsheep_marl.ops", "dogsheep_marl.params", "dogsheep_marl.rules", "dogsheep_marl.actions",
     "dogsheep_marl.errors", "dogsheep_marl.atomic", "dogsheep_marl.resources", "dogsheep_marl.compat",
     "dogsheep_marl.runfiles", "dogsheep_marl.runlock"),
    ("dogsheep_marl.envs", "dogsheep_marl.policies", "dogsheep_marl.dogsheep_v0", "dogsheep_marl.recording"),
    ("dogsheep_marl.evaluation",),
    ("dogsheep_marl.analysis",),
    ("dogsheep_marl.grading", "dogsheep_marl.provenance", "dogsheep_marl.adapters"),
    ("dogsheep_marl.training",),
    ("dogsheep_marl.report", "dogsheep_marl.cli", "dogsheep_marl.__main__", "dogsheep_marl.play",
     "dogsheep_marl.play_window"),
]
TOP = "dogsheep_marl"  # the package's __init__: registration and lazy exports, above every layer


def _name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> int:
    if module == TOP:
        return len(LAYERS)
    best = None
    for i, names in enumerate(LAYERS):
        for prefix in names:
            if (module == prefix or module.startswith(prefix + ".")) and (best is None or len(prefix) > best[1]):
                best = (i, len(prefix))
    assert best is not None, f"{module} is in no layer of tests/test_layers.py"
    return best[0]


def _imports(path: Path):
    """``(imported module, at module level?)`` for every import of the package's own modules."""
    module = _name(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    top_level = {id(node) for node in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                root = ".".join(base + ([node.module] if node.module else []))
            else:
                root = node.module or ""
            names = [root] + [f"{root}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            if name == TOP or name.startswith(TOP + "."):
                target = name
                while target not in MODULES and "." in target:
                    target = target.rsplit(".", 1)[0]
                # A package is imported before any of its modules anyway: not an edge.
                if target in MODULES and target != module and not module.startswith(target + "."):
                    yield target, id(node) in top_level


MODULES = {_name(p) for p in PACKAGE.rglob("*.py")}


def test_no_module_imports_a_higher_layer():
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = _name(path)
        for target, _ in _imports(path):
            if _layer(target) > _layer(module) and target != TOP:
                wrong.append(f"{module} (layer {_layer(module)}) imports {target} (layer {_layer(target)})")
    assert not wrong, "\n".join(sorted(set(wrong)))


def test_the_module_level_imports_have_no_cycle():
    graph = {}
    for path in PACKAGE.rglob("*.py"):
        graph[_name(path)] = {t for t, top in _imports(path) if top and t != TOP}
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, cycles


def test_the_layer_check_sees_a_violation():
    """The checker itself: a rules module importing training would be caught."""
    assert _layer("dogsheep_marl.rules") < _layer("dogsheep_marl.training.loop")
    assert _layer("dogsheep_marl.analysis.oracle") < _layer("dogsheep_marl.grading") < _layer("dogsheep_marl.report.report")


# What reads a run directory without training: the file names and the report's modules that need no
# trained network. TorchRL's collectors (seconds to import) must stay out of them.
LIGHT_READERS = ("dogsheep_marl.runfiles", "dogsheep_marl.report", "dogsheep_marl.report.collect",
                 "dogsheep_marl.report.preset", "dogsheep_marl.report.claims")


def _imports_collectors(*modules: str) -> bool:
    """Whether importing ``modules`` in a fresh interpreter imports ``torchrl.collectors``."""
    code = f"import sys, {', '.join(modules)}; print('torchrl.collectors' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return done.stdout.strip() == "True"


def test_the_run_file_names_and_the_report_readers_import_no_torchrl_collectors():
    from dogsheep_marl import runfiles

    assert (runfiles.CHECKPOINT, runfiles.RESULTS, runfiles.CURVE, runfiles.LOG_DIR) == \
        ("checkpoint.pt", "results.json", "learning_curve.png", "logs")
    assert (runfiles.DOG_CHECKPOINT, runfiles.SHEEP_CHECKPOINT, runfiles.SELFPLAY_CURVE, runfiles.POPULATION_STATE) == \
        ("dog.pt", "sheep.pt", "selfplay_curve.png", "population.pt")
    assert not _imports_collectors(*LIGHT_READERS)


def test_the_import_check_sees_torchrl_collectors():
    """The check itself: the training loop does import the collectors."""
    assert _imports_collectors("dogsheep_marl.runfiles", "dogsheep_marl.training.loop")


def _private_uses(path: Path):
    """Where a module uses a private name (``_x``, not a dunder) of another of the package's modules:
    ``from .other import _x``, or ``other._x`` on a module it imported."""
    module = _name(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    aliases = {}  # a local name bound to one of the package's modules -> that module

    def private(name: str) -> bool:
        return name.startswith("_") and not name.startswith("__")

    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
            root = ".".join(base + ([node.module] if node.module else []))
            if not (root == TOP or root.startswith(TOP + ".")):
                continue
            for a in node.names:
                if f"{root}.{a.name}" in MODULES:
                    aliases[a.asname or a.name] = f"{root}.{a.name}"
                elif root != module and private(a.name):
                    yield f"{module}:{node.lineno} imports {a.name} from {root}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name in MODULES and a.asname:
                    aliases[a.asname] = a.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and private(node.attr) and isinstance(node.value, ast.Name)
                and aliases.get(node.value.id, module) != module):
            yield f"{module}:{node.lineno} uses {aliases[node.value.id]}.{node.attr}"


def test_no_module_uses_another_modules_private_names():
    """A name with a leading underscore is its module's own: what another module needs is public."""
    wrong = [use for path in sorted(PACKAGE.rglob("*.py")) for use in _private_uses(path)]
    assert not wrong, "\n".join(wrong)


def test_the_private_name_check_sees_both_kinds_of_use(tmp_path, monkeypatch):
    """The check itself, on a module written for it: a private import and a private attribute."""
    path = PACKAGE / "training" / "loop.py"
    source = "from .config import _hidden\nfrom . import config\nconfig._other()\n"
    monkeypatch.setattr(Path, "read_text", lambda self, *a, **k: source if self == path else Path.read_bytes(self).decode())
    found = list(_private_uses(path))
    assert len(found) == 2 and "_hidden" in found[0] and "config._other" in found[1]
