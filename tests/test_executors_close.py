"""Closing a Dask cluster quietly (scenarios.studies.executors._close_dask)."""

from __future__ import annotations

import logging

from scenarios.studies import executors


class _Recorder:
    def __init__(self, calls: list[str], fail_run: bool = False) -> None:
        self.calls, self.fail_run = calls, fail_run

    def run(self, fn) -> None:
        self.calls.append(f"run {fn.__name__}")
        if self.fail_run:
            raise OSError("worker gone")

    def close(self) -> None:
        self.calls.append(f"close {type(self).__name__}")


class Client(_Recorder):
    pass


class Cluster(_Recorder):
    pass


def test_an_owned_cluster_is_told_to_be_quiet_then_closed_after_its_client() -> None:
    calls: list[str] = []
    executors._close_dask(Client(calls), Cluster(calls))
    assert calls == ["run _quiet_worker_shutdown", "close Client", "close Cluster"]


def test_a_remote_schedulers_workers_are_left_alone() -> None:
    calls: list[str] = []
    executors._close_dask(Client(calls), None)
    assert calls == ["close Client"]


def test_a_worker_already_gone_does_not_stop_the_close() -> None:
    calls: list[str] = []
    executors._close_dask(Client(calls, fail_run=True), Cluster(calls))
    assert calls[-2:] == ["close Client", "close Cluster"]


def test_the_quiet_shutdown_raises_the_workers_distributed_loggers_to_critical() -> None:
    names = ("distributed.worker", "distributed.core", "distributed.comm")
    before = {n: logging.getLogger(n).level for n in names}
    try:
        executors._quiet_worker_shutdown()
        assert all(logging.getLogger(n).level == logging.CRITICAL for n in names)
    finally:
        for n, level in before.items():
            logging.getLogger(n).setLevel(level)
