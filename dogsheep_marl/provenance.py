"""Where a result came from: the git commit, the packages, and a hash of the code that decides it.

:func:`code_hash` digests the *syntax* of a group of the package's modules
(:data:`CODE_GROUPS`): each module is parsed and its abstract syntax tree,
without docstrings, is hashed, so editing a comment or a docstring changes
nothing, while any change to what the code does changes the hash.

* ``"training"``: what decides a trained network: the rules, the envs, the
  policies, the learners and the training loop. A finished run is skipped
  only when its saved hash matches.
* ``"grade"``: what decides a graded number: the rules, the policies, the
  evaluation, the oracle and the grade. A cached evaluation is reused only
  when its saved hash matches.
* ``"imitation"``: what decides a network imitating the oracle
  (:mod:`dogsheep_marl.training.imitation`): both groups above and that module.
* ``"selfplay"``: what decides a self-play run: the training group and the
  self-play modules (its seats, opponent pools, selections and gradings). A finished
  self-play run is skipped only when its saved hash of this group matches.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.metadata
import platform
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
PACKAGES = ("dogsheep-marl", "torch", "torchrl", "tensordict", "pettingzoo", "gymnasium", "numpy",
            "hydra-core", "omegaconf", "matplotlib")
_RULES = ("ops.py", "params.py", "rules.py", "actions.py", "policies.py")
CODE_GROUPS = {
    "training": _RULES + ("envs/dogsheep.py", "envs/batched.py", "envs/batched_layout.py", "training/envs.py",
                          "training/models.py", "training/networks.py", "training/optim.py", "training/replay.py",
                          "training/exploration.py", "training/dqn.py", "training/ddpg.py", "training/sac.py",
                          "training/ppo.py", "training/rollout.py",
                          "training/learner.py", "training/collector.py", "training/loop.py", "training/run_loop.py",
                          "training/run_state.py", "training/population.py", "training/run_base.py", "training/dog.py",
                          "training/learned.py", "training/config.py", "training/schema.py",
                          "training/schema_rules.py"),
    "grade": _RULES + ("evaluation.py", "grading.py", "analysis/oracle.py", "analysis/oracle_resolution.py",
                       "analysis/oracle_dogs.py", "analysis/oracle_solver.py", "analysis/oracle_minmax.py",
                       "analysis/oracle_solutions.py", "analysis/oracle_response.py", "analysis/oracle_cost.py",
                       "analysis/oracle_grid.py"),
}
# What decides an imitation network (training/imitation.py): the training code, the oracle that
# labels the states, and the module itself. A group of its own, so that adding it does not
# mark the learners' runs as trained by other code.
CODE_GROUPS["imitation"] = tuple(dict.fromkeys(CODE_GROUPS["training"] + CODE_GROUPS["grade"]
                                               + ("training/imitation.py", "training/imitation_config.py",
                                                  "training/imitation_teacher.py")))
# What decides a self-play run (training/selfplay*.py): the training code, and the modules of
# self-play's seats, pools, selections and gradings. A group of its own, for the same reason.
CODE_GROUPS["selfplay"] = CODE_GROUPS["training"] + (
    "training/selfplay.py", "training/selfplay_config.py", "training/selfplay_roles.py", "training/opponent_pool.py",
    "training/selfplay_collector.py", "training/selfplay_grading.py", "training/selfplay_exploitability.py")


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return tree


@lru_cache(maxsize=None)
def code_hash(group: str) -> str:
    """A hex SHA-256 of the syntax (no comments, no docstrings) of the modules of ``group``."""
    if group not in CODE_GROUPS:
        raise ValueError(f"invalid code group {group!r}: must be one of {sorted(CODE_GROUPS)}")
    digest = hashlib.sha256()
    for name in CODE_GROUPS[group]:
        tree = _strip_docstrings(ast.parse((PACKAGE / name).read_text(), filename=name))
        digest.update(name.encode() + b"\0" + ast.dump(tree, include_attributes=False).encode() + b"\0")
    return digest.hexdigest()


CODE_PATHS = ("dogsheep_marl", "configs", "train", "pyproject.toml")


def _git(*args: str) -> str | None:
    """A read-only git query in the package's checkout, or ``None`` outside one."""
    try:
        out = subprocess.run(["git", "--no-optional-locks", "-C", str(PACKAGE.parent), *args],
                             capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def provenance() -> dict:
    """The git commit (and whether the tracked code, :data:`CODE_PATHS`, had changes), the code hashes,
    Python, platform and the versions of the packages that compute a result.
    No path of the machine is recorded."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    inside = _git("rev-parse", "--show-toplevel")
    inside = inside is not None and Path(inside).resolve() == PACKAGE.parent
    # What computed a result: the package, the configs and the entry scripts. The results
    # and docs a reproduction writes into the checkout do not make the next one dirty.
    status = _git("status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS) if inside else None
    from . import evaluation, grading

    return {
        "git_commit": _git("rev-parse", "HEAD") if inside else None,
        "git_dirty": None if status is None else bool(status),
        "code_hash": {group: code_hash(group) for group in CODE_GROUPS},
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "packages": versions,
        "evaluation_protocol": evaluation.PROTOCOL_VERSION,
        "grade_version": grading.GRADE_VERSION,
    }
