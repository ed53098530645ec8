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
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from uavtune.batch.flights import Flight
from uavtune.batch.work import Job, run_flight
from uavtune.errors import UserError

ENGINES = ("local", "ray")


_FRAMES = None  # in a pool worker: the batch's shared frame counter (multiprocessing.Value)


def _init_worker(counter) -> None:
    global _FRAMES
    _FRAMES = counter


def _count_frame() -> None:
    with _FRAMES.get_lock():
        _FRAMES.value += 1


def _pooled_flight(flight: Flight, job: Job, out_dir: str) -> dict:
    return run_flight(flight, job, out_dir, decode_ahead=False, on_frame=_count_frame if _FRAMES else None)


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
    counter = ctx.Value("q", 0)
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker, initargs=(counter,))
    seen = 0

    def report() -> None:
        nonlocal seen
        n = counter.value
        if on_frames is not None and n > seen:
            on_frames(n - seen)
        seen = n

    try:
        pending = {pool.submit(_pooled_flight, f, job, out_dir) for f in flights}
        while pending:
            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            report()
            for fut in done:
                yield fut.result()
    except BaseException:  # interrupted: no new flight starts; those running finish or clean up
        pool.shutdown(wait=False, cancel_futures=True)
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
