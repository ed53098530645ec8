"""Batch throughput, memory and resume (``python -m uavtune.benchmarks.batch_bench [--quick]``).

On N generated nadir flights (640x360, 300 frames = 10 s of video by default, exact truth) with
``groundspeed.corners``, each configuration run as its own ``uavtune batch`` process, in rounds
whose order alternates:

1. flights per minute of ``--jobs 1`` and ``--jobs 2`` (local engine), of ``--jobs 1`` held to one
   core (the per-worker baseline: ``--jobs 1`` decodes on a reader thread, so it uses more than one
   core, while each pool worker decodes inline on its own), and of ``--engine ray`` on a local cluster
   when Ray is installed; the ratios are the medians of the rounds' ratios, with the load average;
2. peak RSS of the largest process of each batch against one ``uavtune run`` of the same flight;
3. resume: a batch killed after about half the flights, run again: how many flights were redone
   against how many were unfinished.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _make_flights(root: Path, n: int, frames: int) -> None:
    from uavtune.synth.nadir import FlightSpec, write_flight

    for i in range(n):
        spec = FlightSpec(
            width=640, height=360, n_frames=frames, seed=100 + i, speed_mps=4.0 + i % 7, yaw_rate_dps=3.0 * (i % 4)
        )
        write_flight(spec, root / f"f{i:02d}", video=True, codec="mp4v")


def _uavtune(*args: str) -> list[str]:
    return [sys.executable, "-m", "uavtune.cli", *args]


CPU_S: list[float] = []  # CPU seconds (user + system, every process) of each measured command


def _measure(cmd: list[str], cpu: int | None = None) -> tuple[float, float]:
    """Wall seconds of a command and the peak RSS (MB) of its largest process, measured from a fresh
    child process (RUSAGE_CHILDREN is a running maximum, so earlier commands must not count).
    ``cpu``: the command is held to that one core (Linux)."""
    pin = f"os.sched_setaffinity(0, {{{cpu}}}); " if cpu is not None else ""
    code = (
        f"import os, resource, subprocess, sys, time; {pin}t = time.perf_counter(); "
        "p = subprocess.run(sys.argv[1:], capture_output=True, text=True); w = time.perf_counter() - t; "
        "sys.stderr.write(p.stderr if p.returncode not in (0, 2) else ''); "
        "u = resource.getrusage(resource.RUSAGE_CHILDREN); print(w, u.ru_maxrss, p.returncode, u.ru_utime + u.ru_stime)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, *cmd], capture_output=True, text=True, env=dict(os.environ, CI="1")
    )
    wall, rss, rc, cpu = out.stdout.split()
    if int(rc) not in (0, 2):
        raise SystemExit(f"{' '.join(cmd)} failed:\n{out.stderr[-2000:]}")
    CPU_S.append(float(cpu))
    return float(wall), float(rss) / 1024.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m uavtune.benchmarks.batch_bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 flights of 90 frames, 2 rounds")
    ap.add_argument("--flights", type=int, default=20)
    ap.add_argument(
        "--frames",
        type=int,
        default=300,
        help="frames per flight (300 = 10 s of video; flights of a few seconds measure mostly the start-up "
        "that every batch pays once)",
    )
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args(argv)
    n, rounds = (8, 2) if a.quick else (a.flights, a.rounds)
    if a.quick:
        a.frames = 90
    try:
        import ray  # noqa: F401

        has_ray = True
    except ImportError:
        has_ray = False
    work = Path(tempfile.mkdtemp(prefix="uavtune-batch-bench-"))
    try:
        flights = work / "flights"
        _make_flights(flights, n, a.frames)
        base = ["batch", str(flights), "--pipeline", "groundspeed.corners", "--quiet"]
        configs = {"jobs 1": ["--jobs", "1"], "jobs 2": ["--jobs", "2"]}
        pinned = hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) >= 2
        if pinned:
            configs["jobs 1, one core"] = ["--jobs", "1"]
        if has_ray:  # a local cluster started once, as a user would have one running
            subprocess.run(
                [
                    str(Path(sys.executable).parent / "ray"),
                    "start",
                    "--head",
                    "--num-cpus=2",
                    "--include-dashboard=false",
                ],
                capture_output=True,
                env=dict(os.environ, CI="1"),
            )
            configs["ray"] = ["--engine", "ray", "--address", "auto"]
        walls: dict[str, list[float]] = {k: [] for k in configs}
        cpus: dict[str, list[float]] = {k: [] for k in configs}
        loads = [os.getloadavg()]
        rss: dict[str, float] = {}
        for r in range(rounds):
            order = list(configs) if r % 2 == 0 else list(reversed(configs))
            for k in order:
                out = work / f"out-{k.replace(' ', '')}-{r}"
                cmd = _uavtune(*base, "--out", str(out), *configs[k])
                cpu = sorted(os.sched_getaffinity(0))[r % 2] if k == "jobs 1, one core" else None
                wall, mb = _measure(cmd, cpu)
                walls[k].append(wall)
                cpus[k].append(CPU_S[-1] / n)
                rss[k] = max(rss.get(k, 0.0), mb)
                shutil.rmtree(out)
        one = flights / "f00"
        _, run_rss = _measure(
            _uavtune(
                "run",
                str(one / "flight.mp4"),
                "--pipeline",
                "groundspeed.corners",
                "--camera",
                str(one / "camera.json"),
                "--telemetry",
                str(one / "telemetry.csv"),
                "--csv",
                str(work / "one.csv"),
                "--quiet",
            )
        )
        print(
            f"uavtune batch benchmark: {n} flights of {a.frames} frames at 640x360, {rounds} rounds, "
            f"{os.cpu_count()} CPUs, load average {' '.join(f'{x:.2f}' for x in loads[0])} at the start, "
            f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} at the end"
        )
        per_min = {k: [n / w * 60 for w in v] for k, v in walls.items()}
        for k in configs:
            cpu = (
                f"; {statistics.median(cpus[k]):.2f} CPU s per flight (every process of the batch)"
                if k != "ray"  # Ray's workers are the cluster's processes, not the batch's
                else ""
            )
            print(f"  {k:16s}: {statistics.median(per_min[k]):6.1f} flights/min (median of {rounds}){cpu}")
        ratios = [a_ / b for a_, b in zip(walls["jobs 1"], walls["jobs 2"])]
        print(f"  jobs 2 / jobs 1: x{statistics.median(ratios):.2f} the flights per minute")
        if pinned:
            ratios = [a_ / b for a_, b in zip(walls["jobs 1, one core"], walls["jobs 2"])]
            print(f"  jobs 2 / jobs 1 on one core: x{statistics.median(ratios):.2f} the flights per minute")
        if has_ray:
            rr = [b / a_ for a_, b in zip(walls["jobs 2"], walls["ray"])]
            print(f"  ray / jobs 2 wall time: x{statistics.median(rr):.2f} (a running local cluster, 2 CPUs)")
        else:
            print("  ray: not installed (pip install 'uavtune[ray]')")
        print(
            f"  peak RSS of the largest process: one `uavtune run` {run_rss:.0f} MB; "
            + ", ".join(f"{k} {v:.0f} MB (x{v / run_rss:.2f})" for k, v in rss.items())
        )

        # resume: kill half-way, run again
        out = work / "out-resume"
        cmd = _uavtune(*base, "--out", str(out), "--jobs", "2")
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ, CI="1"))
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline and len(list(out.glob("*/flight.json"))) < n // 2:
            time.sleep(0.05)
        p.send_signal(signal.SIGTERM)  # not SIGINT: a shell starts background jobs with SIGINT ignored
        p.wait()
        done = {f.parent.name: f.stat().st_mtime_ns for f in out.glob("*/flight.json")}
        subprocess.run(cmd, capture_output=True, env=dict(os.environ, CI="1"))
        after = {f.parent.name: f.stat().st_mtime_ns for f in out.glob("*/flight.json")}
        redone = [k for k in after if k in done and after[k] != done[k]]
        print(
            f"  resume: killed with {len(done)}/{n} flights complete; the re-run ran {len(after) - len(done)} "
            f"unfinished flights and redid {len(redone)} complete ones"
        )
    finally:
        if has_ray:
            subprocess.run([str(Path(sys.executable).parent / "ray"), "stop"], capture_output=True)
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
