"""tools/mutate.py's mutants still apply to the tree (each old text found exactly once).

The mutation run is not part of CI (minutes), so without this a refactor silently retires a
mutant: two of them (the TV sign, the swapped wheel outputs) had stopped applying after the
model gained its rear suspension steer and the controller its steering lead."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _mutate_module():
    spec = importlib.util.spec_from_file_location("mutate", ROOT / "tools" / "mutate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("mutate", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_every_mutant_applies_to_the_tree() -> None:
    mutate = _mutate_module()
    assert len(mutate.MUTANTS) >= 10
    assert mutate.check_patches(mutate.MUTANTS, ROOT) == []
