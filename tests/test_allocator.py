"""The training process keeps freed memory for the next step's tensors (dogsheep_marl.training.allocator).

Each case runs in a process of its own: the C allocator's thresholds are the process's,
and what an earlier test allocated would change what a later one sees.
"""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

GLIBC = pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
                           reason="the setting is glibc's (elsewhere keep_freed_memory does nothing)")

# A 45-member DQN learner (the paper's network, batch 64) takes 20 updates after 5 of warm-up;
# prints the minor page faults per update and what keep_freed_memory returned.
UPDATES = r'''
import resource, sys, torch
from types import SimpleNamespace
from dogsheep_marl.rules import N_OBS
from dogsheep_marl.training.allocator import keep_freed_memory
from dogsheep_marl.training.config import learner_config
from dogsheep_marl.training.learner import StackedLearner

kept = keep_freed_memory() if sys.argv[1] == "kept" else None
again = keep_freed_memory() if sys.argv[1] == "kept" else None
torch.set_num_threads(1)
M, g = 45, torch.Generator().manual_seed(0)
learner = StackedLearner(SimpleNamespace(**learner_config("dqn")), 9, list(range(M)))
for _ in range(300):
    obs = torch.rand(M, N_OBS, generator=g)
    learner.store(obs, obs, torch.randint(9, (M,), generator=g), torch.randn(M, generator=g), torch.zeros(M))
for _ in range(5):
    learner.update(g)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    learner.update(g)
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 20, kept, again)
'''


def faults_per_update(allocator: str) -> tuple[float, str, str]:
    out = subprocess.run([sys.executable, "-c", UPDATES, allocator], capture_output=True, text=True, timeout=120,
                         check=True).stdout.split()
    return float(out[0]), out[1], out[2]


@GLIBC
def test_a_large_populations_updates_fault_no_pages_in_once_freed_memory_is_kept():
    faults, kept, again = faults_per_update("kept")
    assert (kept, again) == ("True", "True")  # set, and setting it again is a no-op that says so
    assert faults < 50, faults


@GLIBC
def test_with_glibcs_own_thresholds_the_same_updates_fault_pages_in_at_every_step():
    """Why the setting exists: the same updates under the C library's defaults."""
    faults, _, _ = faults_per_update("glibc")
    assert faults > 200, faults


def test_with_another_c_library_nothing_is_set_and_it_says_so(monkeypatch):
    from dogsheep_marl.training import allocator

    monkeypatch.setattr(allocator, "_set", None)
    monkeypatch.setattr(allocator.platform, "libc_ver", lambda: ("", ""))
    monkeypatch.setattr(allocator.ctypes, "CDLL", lambda *a: pytest.fail("the C library was called"))
    assert allocator.keep_freed_memory() is False
    assert allocator.keep_freed_memory() is False  # tried once: not again
