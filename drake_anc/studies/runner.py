"""Runs a study's pending runs: on Dask (a LocalCluster of worker processes,
which ignore SIGINT, or an existing scheduler: :func:`connect_scheduler`,
:func:`check_workers`) or one after the other in this process
(``workers=0``), through :class:`Executor`.  Each run writes its own records
(``sweep.run_one``); a Ctrl-C or SIGTERM cancels what has not started and
stops the workers at once.

See docs/apps.md ("compare", "sweep", and what a Ctrl-C keeps) and
docs/studies.md."""

from __future__ import annotations

import logging
import os
import re
import signal
import threading
from typing import Callable, Dict, List, Optional, Tuple

from dask.distributed import Client, LocalCluster, as_completed

from ..version import __version__
from ..outputs.files import held_signals
from .sweep import StudyError, run_one

#: ``(run id, scenario YAML, point)``
Job = Tuple[str, str, dict]


def silence_dask_logs():
    """Dask's shutdown chatter (CancelledError, closed streams, killed
    workers) after an interrupt is not for the user.  Each logger of the
    three families is silenced, not only its root: Dask's logging config
    gives some children levels of their own (``tornado.application:
    error``), which a parent's level does not override (CI once showed a
    ``tornado.application`` traceback from distributed's ``sync`` after a
    Ctrl-C)."""
    families = ("distributed", "tornado", "asyncio")
    names = [n for n in list(logging.root.manager.loggerDict) if n.split(".")[0] in families]
    for name in (*families, *names):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def describe_error(e: BaseException) -> str:
    return " ".join(f"{type(e).__name__}: {e}".split())


class SchedulerError(StudyError):
    """``--scheduler`` names no Dask scheduler that answers, or one with no
    worker that can run the study."""


#: How long to wait for ``--scheduler`` to answer, and then for a worker to
#: join it and to answer (s each; ``DRAKE_ANC_SCHEDULER_TIMEOUT``).
SCHEDULER_TIMEOUT = 10.0


def scheduler_timeout() -> float:
    try:
        timeout = float(os.environ.get("DRAKE_ANC_SCHEDULER_TIMEOUT", SCHEDULER_TIMEOUT))
    except ValueError:
        return SCHEDULER_TIMEOUT
    return timeout if timeout > 0 and timeout < float("inf") else SCHEDULER_TIMEOUT


def _within(timeout: float, fn, name: str):
    """``fn()`` in a thread, waited for ``timeout`` seconds at most: ``(True,
    result)``, ``(False, exception)`` or None when it did not return in time
    (Dask's own timeouts do not cover a peer that accepts and never answers)."""
    box = {}

    def call():
        try:
            box["result"] = fn()
        except BaseException as e:  # noqa: BLE001 - reported by the caller
            box["error"] = e

    thread = threading.Thread(target=call, name=name, daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        return None
    return (False, box["error"]) if "error" in box else (True, box["result"])


def connect_scheduler(address: str, timeout: float = None):
    """A Client of the scheduler at ``address`` with workers that can run the
    study (:func:`check_workers`), or :class:`SchedulerError`."""
    timeout = scheduler_timeout() if timeout is None else timeout

    def connect():
        return Client(address, timeout=f"{timeout}s")

    answer = _within(timeout + 2.0, connect, "drake_anc-connect-scheduler")
    if answer is None:
        silence_dask_logs()
        raise SchedulerError(f"--scheduler {address}: no Dask scheduler answered within {timeout:g} s")
    ok, client = answer
    if not ok:
        raise SchedulerError(f"--scheduler {address}: {describe_error(client)}")
    try:
        check_workers(client, address, timeout)
    except BaseException:
        _close_quietly(client)
        raise
    return client


def worker_probe() -> str:
    """Run on every worker by :func:`check_workers`: a worker that cannot
    import ``drake_anc`` fails to unpickle it (by reference, as the runs'
    ``sweep.run_one``) and says why.  Returns the version it imports."""
    return __version__


def check_workers(client, address: str, timeout: float) -> None:
    """Before anything is written: the scheduler has a worker (one joins
    within ``timeout``) and every worker it has can import ``drake_anc``.
    A worker that cannot would break on the first run sent to it (its
    connection to the scheduler dropped), and runs with no worker to go to
    wait for ever; so either is :class:`SchedulerError`, one line."""
    hint = f"start workers that can import drake_anc (dask worker {address}, with drake_anc installed)"
    answer = _within(timeout + 2.0, lambda: client.wait_for_workers(1, timeout=timeout),
                     "drake_anc-wait-for-workers")
    if answer is None or not answer[0]:
        raise SchedulerError(f"--scheduler {address}: the scheduler has no workers (none joined within "
                             f"{timeout:g} s); {hint}")
    answer = _within(timeout, lambda: client.run(worker_probe, on_error="return"), "drake_anc-probe-workers")
    if answer is None:
        raise SchedulerError(f"--scheduler {address}: its workers did not answer within {timeout:g} s; {hint}")
    ok, replies = answer
    if not ok:
        raise SchedulerError(f"--scheduler {address}: its workers could not be asked whether they can import "
                             f"drake_anc: {describe_error(replies)}")
    bad = {worker: reply for worker, reply in replies.items() if isinstance(reply, BaseException)}
    if bad:
        worker, reply = next(iter(bad.items()))
        raise SchedulerError(f"--scheduler {address}: {len(bad)} of {len(replies)} workers cannot import drake_anc "
                             f"(first, {worker}: {_worker_error(reply)}); {hint}")


def _worker_error(e: BaseException) -> str:
    """The worker's own error: Dask wraps an error while unpickling in an
    ``Exception`` whose message is the original's repr (``ImportError('...')``)."""
    if type(e) is Exception and len(e.args) == 1:
        match = re.fullmatch(r"(\w+)\(('|\")(.*)\2\)", str(e.args[0]), re.S)
        if match:
            return " ".join(f"{match[1]}: {match[3]}".split())
    return describe_error(e)


def _close_quietly(client) -> None:
    try:
        client.close(timeout=2)
    except Exception:  # noqa: BLE001 - closing a client of a scheduler we refuse
        pass


class Executor:
    """Where the runs go: this process (``workers=0``), a LocalCluster
    (started when the first runs are submitted) or an existing scheduler
    (connected and its workers checked when made, so a bad address, or a
    scheduler with no worker that can run the study, is found before
    anything is written)."""

    def __init__(self, workers: int = 2, scheduler: Optional[str] = None):
        self.workers = workers
        self.client = connect_scheduler(scheduler) if scheduler else None
        self.cluster = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self):
        client, cluster, self.client, self.cluster = self.client, self.cluster, None, None
        for closer in (client, cluster):
            if closer is not None:
                try:
                    closer.close()
                except Exception:  # noqa: BLE001 - closing what is done: nothing left to lose
                    pass

    def run(self, pending: List[Job], runs_dir, steady_after: float,
            on_done: Optional[Callable[[str], None]] = None) -> Dict[str, str]:
        """Runs ``pending``; returns ``{run id: error}`` of the runs that
        raised (a diverged run is a result, not an error).  ``on_done(run_id)``
        after each run, finished or failed."""
        if self.client is None and self.workers == 0:
            return _run_here(pending, runs_dir, steady_after, on_done)
        return self._run_on_dask(pending, runs_dir, steady_after, on_done)

    def _run_on_dask(self, pending, runs_dir, steady_after, on_done):
        errors = {}
        try:
            if self.client is None:
                _start_cluster(self)  # (a Ctrl-C held meanwhile arrives right after)
                self.client = Client(self.cluster)
            futures = {self.client.submit(run_one, text, point, steady_after, str(runs_dir), key=f"run-{rid}",
                                          pure=False): rid for rid, text, point in pending}
            for future in as_completed(futures):
                rid = futures[future]
                try:
                    future.result()
                except Exception as e:  # noqa: BLE001 - a run that raised (not one that diverged: a result)
                    errors[rid] = describe_error(e)
                if on_done is not None:
                    on_done(rid)
        except KeyboardInterrupt:
            client, cluster, self.client, self.cluster = self.client, self.cluster, None, None
            _stop_now(client, cluster, list(futures) if "futures" in locals() else [])
            raise
        return errors


def _run_here(pending, runs_dir, steady_after, on_done):
    errors = {}
    for rid, text, point in pending:
        try:
            run_one(text, point, steady_after, str(runs_dir))
        except Exception as e:  # noqa: BLE001 - a run that raised is reported, the others go on
            errors[rid] = describe_error(e)
        if on_done is not None:
            on_done(rid)
    return errors


def _start_cluster(executor: "Executor") -> None:
    """Starts the LocalCluster whose worker processes ignore SIGINT (module
    docstring) as ``executor.cluster``.

    SIGINT is *blocked* in this thread while the cluster starts: the thread
    that Dask starts to run the cluster, and the worker processes it spawns,
    inherit the blocked mask, so a Ctrl-C in a terminal never reaches them;
    here the signal waits and is delivered (KeyboardInterrupt) once the
    cluster is ``executor.cluster``, to be stopped like any other.  SIGTERM
    and SIGHUP are held for the same moment (``held_signals``)."""
    try:
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    except (AttributeError, ValueError, OSError):  # no such call here
        blocked = None
    try:
        with held_signals():
            executor.cluster = LocalCluster(n_workers=executor.workers, threads_per_worker=1, processes=True,
                                            host="127.0.0.1", dashboard_address=":0",
                                            scheduler_kwargs={"dashboard": False}, silence_logs=logging.ERROR)
    finally:
        if blocked is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


def _stop_now(client, cluster, futures):
    """After an interrupt: no waiting on running simulations, no chatter.
    With an existing scheduler, the study's runs are cancelled there (its
    workers are not ours to kill)."""
    silence_dask_logs()
    previous = {}
    for s in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not break the cleanup
        try:
            previous[s] = signal.signal(s, signal.SIG_IGN)
        except ValueError:
            pass
    try:
        if cluster is not None:
            _kill_local_workers(cluster)
        elif client is not None and futures:
            try:
                client.cancel(futures, force=True)
            except Exception:  # noqa: BLE001 - best effort
                pass
        for closer in (client, cluster):
            if closer is None:
                continue
            try:
                closer.close(timeout=2)
            except Exception:  # noqa: BLE001 - the workers are gone; whatever Dask says now is noise
                pass
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _kill_local_workers(cluster):
    """Kills the LocalCluster's worker processes (SIGKILL: a running
    simulation writes nothing until it ends, so nothing is lost)."""
    for nanny in list(getattr(cluster, "workers", {}).values()):
        process = getattr(getattr(nanny, "process", None), "process", None)
        pid = getattr(process, "pid", None)
        if pid:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
