"""Where the runs of a study run (``drake_anc.studies.runner``): in this process
without Dask, and a Dask scheduler that cannot run anything refused (exit 2,
nothing written)."""

from __future__ import annotations

import csv
import logging
import os
import subprocess
import sys
import time

import pytest

from app_support import QUICK, TINY_STUDY, assert_one_line, run_here, write_study

from drake_anc.cli.common import EXIT_BAD_INPUT


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_workers_zero_runs_without_dask(capsys, tmp_path, monkeypatch):
    import drake_anc.studies.runner as runner

    def no_cluster(*args, **kwargs):
        raise AssertionError("a LocalCluster was started")
    monkeypatch.setattr(runner, "_start_cluster", no_cluster)
    out = tmp_path / "sweep"
    code, _, err = run_here(capsys, "sweep", "--study", write_study(tmp_path, TINY_STUDY), "--out", out,
                            *QUICK["sweep"])
    assert code == 0, err
    assert len(read_rows(out / "results.csv")) == 2
    assert os.listdir(out / "runs")


@pytest.fixture
def scheduler_without_workers(monkeypatch):
    """A real Dask scheduler (in this process) that has no workers.  What
    the scheduler itself logs is not the app's (a remote scheduler's log is
    not on the app's stderr)."""
    from dask.distributed import LocalCluster
    monkeypatch.setenv("DRAKE_ANC_SCHEDULER_TIMEOUT", "1")
    scheduler_log = logging.getLogger("distributed.scheduler")
    level = scheduler_log.level
    scheduler_log.setLevel(logging.CRITICAL + 1)
    cluster = LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=":0",
                           scheduler_kwargs={"dashboard": False}, silence_logs=logging.CRITICAL)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()
        scheduler_log.setLevel(level)


def test_a_scheduler_without_workers_is_refused_within_the_timeout(scheduler_without_workers):
    from drake_anc.studies.runner import Executor, SchedulerError
    start = time.monotonic()
    with pytest.raises(SchedulerError, match="the scheduler has no workers") as e:
        with Executor(2, scheduler_without_workers):
            pass
    assert time.monotonic() - start < 30
    assert str(e.value).startswith(f"--scheduler {scheduler_without_workers}: ")


@pytest.mark.parametrize("app", ["sweep", "compare"])
def test_a_study_on_a_scheduler_without_workers_exits_2_and_writes_nothing(capsys, tmp_path, app,
                                                                         scheduler_without_workers):
    out = tmp_path / "out"
    argv = ["--study", write_study(tmp_path / "in", TINY_STUDY), "--quiet"] if app == "sweep" else \
        [a for a in QUICK["compare"] if a not in ("--workers", "0")]
    code, _, err = run_here(capsys, app, *argv, "--out", out, "--scheduler", scheduler_without_workers)
    assert code == EXIT_BAD_INPUT
    assert_one_line(err, f"--scheduler {scheduler_without_workers}", "has no workers", "drake_anc")
    assert not out.exists()


@pytest.mark.slow
def test_a_scheduler_whose_worker_cannot_import_drake_anc_is_refused(capsys, tmp_path, scheduler_without_workers,
                                                                     monkeypatch):
    """A worker started where ``drake_anc`` is not importable (a package of
    that name that fails to import shadows it): the study used to hang at
    0/N, the worker dropping its connection on the first run."""
    monkeypatch.setenv("DRAKE_ANC_SCHEDULER_TIMEOUT", "60")  # the worker starts in a busy machine
    stub = tmp_path / "elsewhere" / "drake_anc"
    stub.mkdir(parents=True)
    (stub / "__init__.py").write_text("raise ImportError('no drake_anc on this worker')\n")
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", scheduler_without_workers,
                               "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                              env={**os.environ, "PYTHONPATH": str(stub.parent)}, cwd=stub.parent,  # not the checkout
                              stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        out = tmp_path / "out"
        code, _, err = run_here(capsys, "sweep", "--study", write_study(tmp_path / "in", TINY_STUDY), "--quiet",
                                "--out", out, "--scheduler", scheduler_without_workers)
    finally:
        worker.terminate()
        worker.wait(timeout=30)
    assert code == EXIT_BAD_INPUT
    assert_one_line(err, f"--scheduler {scheduler_without_workers}", "1 of 1 workers cannot import drake_anc",
                    "ImportError: no drake_anc on this worker")
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.filterwarnings("error")
def test_the_local_cluster_starts_quietly_beside_another_on_the_dashboards_port():
    """Two studies at once (or two pytest workers): the second LocalCluster's
    HTTP server used to want Dask's 8787 too and warned ("Port 8787 is already
    in use"), a second line on the app's stderr; it takes a free port."""
    import socket

    from drake_anc.studies.runner import Executor, _start_cluster
    held = socket.socket()
    try:
        try:
            held.bind(("127.0.0.1", 8787))
            held.listen()
        except OSError:
            pass  # something holds it already: the case under test all the same
        executor = Executor(workers=1)
        try:
            _start_cluster(executor)
            assert executor.cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        finally:
            executor.close()
    finally:
        held.close()


def test_silencing_dask_reaches_the_loggers_its_config_gives_levels_of_their_own():
    """Dask's logging config sets ``tornado.application`` to ``error``
    itself, which a parent's level does not override: after an interrupt
    its traceback (from distributed's ``sync``) reached the user once."""
    import logging

    import distributed  # noqa: F401 - its logging config

    from drake_anc.studies.runner import silence_dask_logs
    names = [n for n in list(logging.root.manager.loggerDict) if n.split(".")[0] in ("distributed", "tornado")]
    names += ["tornado.application", "distributed.client"]
    saved = {n: logging.getLogger(n).level for n in names}
    try:
        assert logging.getLogger("tornado.application").getEffectiveLevel() <= logging.ERROR
        silence_dask_logs()
        assert all(logging.getLogger(n).getEffectiveLevel() > logging.CRITICAL for n in names)
    finally:
        for n, level in saved.items():
            logging.getLogger(n).setLevel(level)
