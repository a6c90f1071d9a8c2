"""The last few uncached solutions, kept in this process: a solve asked for twice in a row is done once.

A learned dog's best response and a sheep's own best dog are solved once per policy and not
cached on disk (:mod:`.oracle`). A self-play run asks for both at its last periodic grading
and again in its final grade, of the same final policies; :func:`recall` answers the second
from memory. The key is the solve's own (its game, resolution, safety and a digest of the
policy's table on the grid), so a hit is the same solve, exactly.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np

# Solutions kept: a population of 15 self-play members grades all of them after training, so the
# last gradings' 30 solves must still be here (each 2-30 MB of tables: at most about 1 GB).
KEEP = 40
_recent: OrderedDict = OrderedDict()


def recall(key: str, solve):
    """The solver kept under ``key``, or ``solve()``'s, kept (the oldest dropped beyond :data:`KEEP`)."""
    if key in _recent:
        _recent.move_to_end(key)
        return _recent[key]
    solver = solve()
    _recent[key] = solver
    while len(_recent) > KEEP:
        _recent.popitem(last=False)
    return solver


def policy_digest(policy, on_nodes) -> str:
    """A digest of what a policy does: its network's weights (a learned policy: its class,
    architecture and every tensor of its ``network``), else its actions on the grid's nodes
    (``on_nodes()``, an array: what the sweep reads of it)."""
    h = hashlib.sha256()
    network = getattr(policy, "network", None)
    if network is None or not hasattr(network, "state_dict"):
        h.update(np.ascontiguousarray(on_nodes()).tobytes())
        return "nodes:" + h.hexdigest()
    h.update(f"{type(policy).__qualname__}:{getattr(policy, 'architecture', None)!r}".encode())
    for name, tensor in network.state_dict().items():
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return "weights:" + h.hexdigest()


def clear() -> None:
    """Forget every kept solution: a caller that changes a solver's tables in place (a test's
    ablation) clears before it solves, so that it gets its own solver, and after, so that no
    later solve is answered with the changed one."""
    _recent.clear()
