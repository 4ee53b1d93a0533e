"""Buffered (zero-copy) calls give exactly what ordinary CasADi calls give, call after call."""

from __future__ import annotations

import casadi as ca
import numpy as np

from mpcc.fastcall import BufferedFunction


def test_buffered_calls_of_an_expression_match_ordinary_calls() -> None:
    x = ca.MX.sym("x", 3)
    p = ca.MX.sym("p", 2)
    f = ca.Function("f", [x, p], [ca.sin(x) * p[0], ca.sumsqr(x) + p[1]])
    fast = BufferedFunction(f)
    rng = np.random.default_rng(0)
    for _ in range(5):  # repeated calls: every call must read the new inputs
        xv, pv = rng.normal(size=3), rng.normal(size=2)
        a, b = fast(xv, pv)
        ra, rb = f(xv, pv)
        np.testing.assert_array_equal(a, np.asarray(ra).ravel())
        np.testing.assert_array_equal(b, np.asarray(rb).ravel())


def test_buffered_qp_solves_match_ordinary_calls_on_every_call() -> None:
    """Regression: casadi 3.8.2's hpipm conic wrote its result into a buffer only on the first
    evaluation after set_res; BufferedFunction registers the buffers before every call."""
    h = ca.DM([[2.0, 0.0], [0.0, 1.0]])
    a = ca.DM([[1.0, 1.0]])
    qp = ca.conic(
        "qp", "hpipm", {"h": h.sparsity(), "a": a.sparsity()},
        {"N": 0, "nx": [2], "nu": [0], "ng": [1], "error_on_fail": False,
         "hpipm": {"mode": "speed_abs"}},
    )  # fmt: skip
    fast = BufferedFunction(qp)
    for g in ([1.0, -1.0], [-3.0, 2.0], [0.5, 0.5]):
        inputs = {"h": h.nonzeros(), "g": g, "a": a.nonzeros(), "lba": -1.0, "uba": 1.0}
        inputs.update(lbx=[-5.0, -5.0], ubx=[5.0, 5.0])
        for name, value in inputs.items():
            fast.set(name, np.asarray(value, dtype=float))
        (x_fast, *_rest) = fast()
        x_ref = np.asarray(qp(h=h, g=g, a=a, lba=-1, uba=1, lbx=-5, ubx=5)["x"]).ravel()
        np.testing.assert_allclose(x_fast, x_ref, atol=1e-9)
        assert fast.stats()["success"]


def test_dense_restores_the_full_matrix_of_a_sparse_result() -> None:
    x = ca.MX.sym("x", 3)
    f = ca.Function("f", [x], [ca.diag(x)])  # 3 nonzeros of a 3x3 matrix
    fast = BufferedFunction(f)
    fast(np.array([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(fast.dense(0), np.diag([1.0, 2.0, 3.0]))


def test_dense_keeps_column_major_order_of_a_dense_result() -> None:
    x = ca.MX.sym("x", 6)
    f = ca.Function("f", [x], [ca.reshape(x, 2, 3)])
    fast = BufferedFunction(f)
    fast(np.arange(6.0))
    np.testing.assert_array_equal(fast.dense(0), np.asarray(f(np.arange(6.0))))
