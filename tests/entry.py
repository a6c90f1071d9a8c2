"""The entry scripts as the tests call them: ``train/reproduce.py``'s ``main``, loaded from the package's copy."""

from __future__ import annotations

import importlib.util

from dogsheep_marl.resources import train_script


def reproduce_main():
    """``train/reproduce.py``'s ``main`` (the script is not a module of the package)."""
    spec = importlib.util.spec_from_file_location("reproduce", train_script("reproduce"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main
