"""Where a batch's flights run: a process pool on this machine, or a Ray cluster.

Both engines take the same flights and job and yield the same flight documents as the flights
finish, so the summary does not depend on the engine. ``local`` with one job runs the flights in
this process; with K jobs in K worker processes (started fresh, not forked, so no worker
inherits another library's threads). ``ray`` sends one task per flight (one CPU each) to the
cluster at ``address`` (``auto``: the running one; none: a local cluster started for the batch);
every node needs uavtune installed and the flights' files at the same paths.

Decoding: one flight in this process decodes on a reader thread while its pipeline runs (as
``uavtune run`` does, so ``--jobs 1`` uses a second core for decoding); pool workers and Ray tasks
decode inline, one core each, since K of them already fill K cores — a reader thread per worker
would only make the workers compete for the cores. Pool workers count their frames in one shared
counter, which the batch's progress bar reads; a Ray task reports its flight only when it ends.

A signal stops the whole batch and leaves no temporary file beside the outputs. A worker turns
SIGINT, SIGTERM and SIGHUP into :class:`~uavtune.errors.Interrupted` while it runs a flight: the
flight's temporary files are removed and the worker exits with 128 + the signal number (an idle
worker just exits), so a terminal's Ctrl-C or hang-up, which reach every process of the group,
are handled where they land. The parent, stopped by a signal of its own or seeing a worker that
exited so, cancels the flights not started and stops the running workers the same way (SIGTERM),
waits for them and exits 128 + N itself.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from uavtune.batch.flights import Flight
from uavtune.batch.work import Job, run_flight
from uavtune.errors import Interrupted, UserError, remove_live_temps

#: how long the parent waits for a stopped worker to clean up before it kills it
STOP_WAIT_S = 20.0
_SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None)
_in_flight = False


def _worker_signal(signum, frame) -> None:
    for sig in _SIGNALS:  # the first signal stops the flight; a second (the parent's SIGTERM) waits for the cleanup
        signal.signal(sig, _ignore)
    if _in_flight:
        raise Interrupted(signum)
    os._exit(128 + signum)  # idle: nothing to clean up


def _ignore(signum, frame) -> None:
    """A handler that does nothing (not SIG_IGN: a signal already pending would raise OSError)."""


_FRAMES = None  # in a pool worker: the batch's shared frame counter (multiprocessing.Value)


def _worker_init(counter=None) -> None:
    global _FRAMES
    _FRAMES = counter
    for sig in _SIGNALS:
        signal.signal(sig, _worker_signal)


def _count_frame() -> None:
    with _FRAMES.get_lock():
        _FRAMES.value += 1


def _worker_flight(flight: Flight, job: Job, out_dir: str) -> dict:
    """:func:`run_flight` in a pool worker: a signal removes the flight's temporary files and
    ends the worker with 128 + the signal number (which the parent reads as that signal)."""
    global _in_flight
    _in_flight = True
    try:
        return run_flight(flight, job, out_dir, decode_ahead=False, on_frame=_count_frame if _FRAMES else None)
    except Interrupted as e:
        remove_live_temps()
        os._exit(e.exit_code)
    finally:
        _in_flight = False


def _start_resource_tracker() -> None:
    """multiprocessing's resource tracker (a process of its own) ignores SIGINT and SIGTERM but not
    SIGHUP: a terminal's hang-up would kill it and make every worker print a traceback. Started
    here with SIGHUP ignored (an ignored signal stays ignored in the process it starts)."""
    from multiprocessing import resource_tracker

    hup = getattr(signal, "SIGHUP", None)
    try:
        old = signal.signal(hup, signal.SIG_IGN) if hup is not None else None
    except ValueError:  # not the main thread: leave it to multiprocessing
        return
    try:
        resource_tracker.ensure_running()
    finally:
        if old is not None:
            signal.signal(hup, old)


def _stop_workers(pool: ProcessPoolExecutor, procs: list) -> None:
    """Cancel what has not started; SIGTERM the running workers (each removes its temporary files)
    and wait for them."""
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            try:
                p.terminate()
            except (OSError, ValueError):
                pass
    for p in procs:
        p.join(STOP_WAIT_S)
        if p.is_alive():
            p.kill()
            p.join(STOP_WAIT_S)


ENGINES = ("local", "ray")


def run_local(
    flights: list[Flight], job: Job, out_dir: str, jobs: int, on_frames: Callable[[int], None] | None = None
) -> Iterator[dict]:
    """The flights' documents as they finish; ``on_frames(n)`` is told of every ``n`` frames done."""
    if jobs <= 1:
        tick = (lambda: on_frames(1)) if on_frames else None
        for f in flights:
            yield run_flight(f, job, out_dir, on_frame=tick)
        return
    ctx = multiprocessing.get_context("spawn")
    _start_resource_tracker()
    counter = ctx.Value("q", 0)
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init, initargs=(counter,))
    procs: list = []
    seen = 0

    def report() -> None:
        nonlocal seen
        n = counter.value
        if on_frames is not None and n > seen:
            on_frames(n - seen)
        seen = n

    try:
        pending = {pool.submit(_worker_flight, f, job, out_dir) for f in flights}
        procs = list((getattr(pool, "_processes", None) or {}).values())  # the executor's own table
        while pending:
            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            report()
            for fut in done:
                yield fut.result()
    except BrokenProcessPool:
        _stop_workers(pool, procs)
        codes = {p.exitcode for p in procs}
        for sig in _SIGNALS:
            if 128 + sig in codes:  # a worker stopped by a signal (a terminal's reach every process)
                raise Interrupted(sig) from None
        raise UserError(
            "batch: a worker process ended without its result (killed, or out of memory); "
            "the flights done are in the summary, run the batch again to resume"
        ) from None
    except BaseException:  # a signal: no new flight starts, the running ones stop
        _stop_workers(pool, procs)
        raise
    pool.shutdown()


def run_ray(flights: list[Flight], job: Job, out_dir: str, address: str | None) -> Iterator[dict]:
    try:
        import ray
    except ImportError:
        raise UserError("--engine ray needs Ray: pip install 'uavtune[ray]'") from None
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise UserError(f"--address {address}: cannot reach a Ray cluster ({e})") from None
    try:
        task = ray.remote(num_cpus=1)(run_flight)
        pending = [task.remote(f, job, out_dir, decode_ahead=False) for f in flights]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()
