"""The on-disk code cache: concurrent builds, corrupt entries (small functions: fast to compile)."""

from __future__ import annotations

import multiprocessing as mp

import casadi as ca
import numpy as np
import pytest

from mpcc import codegen


def _functions() -> list[ca.Function]:
    x = ca.SX.sym("x", 3)
    return [
        ca.Function("tiny_a", [x], [ca.sin(x) * ca.sumsqr(x)]),
        ca.Function("tiny_b", [x], [ca.jacobian(ca.exp(x), x)]),
    ]


def _build_in(cache: str, key: str, queue) -> None:  # runs in a spawned process
    import os

    os.environ["MPCC_TESTBED_CACHE"] = cache
    fns, compiled, note = codegen.load_or_build(_functions(), key)
    value = np.asarray(fns["tiny_a"]([0.1, 0.2, 0.3])).ravel().tolist()
    queue.put((compiled, note, value))


needs_compiler = pytest.mark.skipif(
    codegen.find_compiler() is None, reason="no C compiler: the uncompiled path is tested elsewhere"
)


@needs_compiler
def test_two_processes_building_the_same_problem_at_once_both_get_a_working_library(
    tmp_path,
) -> None:
    """Atomic writes: each build compiles under a temporary name and renames it into place, so
    a process never loads a half-written library, whoever finishes first."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [
        ctx.Process(target=_build_in, args=(str(tmp_path), "same_key", queue)) for _ in range(2)
    ]
    for p in procs:
        p.start()
    results = [queue.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    expected = np.asarray(_functions()[0]([0.1, 0.2, 0.3])).ravel()
    for compiled, note, value in results:
        assert compiled, note
        np.testing.assert_allclose(value, expected, rtol=1e-12)
    entry = tmp_path / "same_key"
    assert (entry / f"{codegen.LIB_NAME}.so").is_file()
    leftovers = [p.name for p in entry.iterdir() if p.name != f"{codegen.LIB_NAME}.so"]
    assert leftovers == []  # no temporary build directories or half-moved files remain


@needs_compiler
def test_a_corrupt_cache_entry_is_rebuilt(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("MPCC_TESTBED_CACHE", str(tmp_path))
    lib = tmp_path / "corrupt_key" / f"{codegen.LIB_NAME}.so"
    lib.parent.mkdir()
    lib.write_bytes(b"not a shared library")
    fns, compiled, _ = codegen.load_or_build(_functions(), "corrupt_key")
    assert compiled
    expected = np.asarray(_functions()[1]([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(np.asarray(fns["tiny_b"]([0.1, 0.2, 0.3])), expected)
