"""Tuning: what a study finds from a poor start, on the source and on flights it never saw, and how
fast trials run (``uavtune bench tune`` or ``python -m uavtune.benchmarks.tune_bench [--quick]``).

1. ``groundspeed.corners`` from a deliberately poor preset, ``--trials 40 --seed 0`` on
   ``sample:nadir``; the start, the declared defaults and the tuned preset scored (median and p95
   of the relative speed error against the truth, every frame) on the sample and on three
   generated flights the study never saw (other speeds, yaw rates, altitudes, seeds);
2. the overhead of a trial: its wall time against the pipeline's own time over its frames;
3. trials per minute, in rounds whose order alternates: one worker process and two (OpenCV on one
   thread each, the frames decoded once and mapped by the workers), two with Optuna's journal file
   instead of SQLite, and one plain process with OpenCV's default threads (``--jobs 1``). The rate
   is the trials finished between the first trial's start and the last one's end (the workers'
   start-up is reported apart); the ratios are the medians of the rounds' ratios, with the load
   average beside them.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

POOR = {"max_corners": 20, "win_size": 5, "max_level": 0, "global_init": "none", "rescue": False, "ransac_px": 20}
UNSEEN = [
    {"speed_mps": 15.0, "yaw_rate_dps": 12.0, "altitude_m": 60.0, "seed": 31},
    {"speed_mps": 5.0, "yaw_rate_dps": -8.0, "altitude_m": 25.0, "seed": 32, "noise_sigma": 3.0},
    {"speed_mps": 22.0, "yaw_rate_dps": 4.0, "altitude_m": 80.0, "seed": 33, "blur_exposure": 0.5},
]


def _rates(work: Path, rounds: int, trials: int) -> tuple[dict, list[float], tuple]:
    """Trials per minute of each configuration (see the module docstring, 3.), the per-trial
    overhead of the two-worker runs, and the load averages at the start and the end."""
    import os

    from uavtune.pipelines import get_pipeline
    from uavtune.session import Inputs
    from uavtune.tune.space import choose
    from uavtune.tune.study import Spec, open_study, run, run_workers

    ps = get_pipeline("groundspeed.corners").param_set()
    configs = {
        "1 worker": ("db", 1),
        "2 workers": ("db", 2),
        "2 workers, journal file": ("log", 2),
        "plain process (OpenCV threads)": ("db", 0),
    }
    out = {k: {"rate": [], "startup": [], "over": [], "cpu": []} for k in configs}
    load0 = os.getloadavg()
    for r in range(rounds):
        for k in list(configs) if r % 2 == 0 else list(reversed(configs)):
            kind, jobs = configs[k]
            name = f"rate-{r}-{k.split(' ')[0]}{jobs}"
            storage = str(work / f"{name}.log") if kind == "log" else f"sqlite:///{work / f'{name}.db'}"
            spec = Spec(
                inputs=Inputs(source="sample:nadir", pipeline="groundspeed.corners"),
                truth=None,
                names=tuple(p.name for p in choose(ps)),
                start=tuple(sorted(ps.defaults().items())),
                objective="pareto",
                storage=storage,
                study_name="rate",
                max_frames=60,
            )
            t0 = time.time()
            if jobs:
                run_workers(spec, trials, None, r, jobs)
            else:
                run(spec, trials, None, r, 1)
            done = [t for t in open_study(spec, None).trials if t.state.name == "COMPLETE"]
            first = min(t.datetime_start.timestamp() for t in done)
            last = max(t.datetime_complete.timestamp() for t in done)
            out[k]["rate"].append(len(done) / (last - first) * 60)
            out[k]["startup"].append(first - t0)
            out[k]["over"] += [
                (t.duration.total_seconds() - t.user_attrs["pipeline_s"]) / t.duration.total_seconds()
                for t in done
                if "pipeline_s" in t.user_attrs
            ]
            out[k]["cpu"] += [t.user_attrs["cpu_s"] for t in done if "cpu_s" in t.user_attrs]
    return out, (load0, os.getloadavg())


def _print_rates(work: Path, quick: bool) -> None:
    rates, starts = _rates(work, rounds=2 if quick else 3, trials=8 if quick else 16)
    loads = [" ".join(f"{x:.2f}" for x in la) for la in starts]
    print(
        f"  trials per minute (trials of 60 frames at 960x540, median of the rounds; load average "
        f"{loads[0]} at the start, {loads[1]} at the end):"
    )
    base = rates["1 worker"]
    for k, v in rates.items():
        ratio = statistics.median([x / y for x, y in zip(v["rate"], base["rate"])])
        print(
            f"    {k:31s} {statistics.median(v['rate']):6.1f} (x{ratio:.2f} of 1 worker); start-up before the "
            f"first trial {statistics.median(v['startup']):.1f} s; per trial: {statistics.median(v['cpu']):.2f} "
            f"CPU s (x{statistics.median(v['cpu']) / statistics.median(base['cpu']):.2f}), overhead "
            f"{statistics.median(v['over']):.1%} of its wall time"
        )
    print(
        "    (CPU seconds per trial: more with two workers than with one means that the processes slow each "
        "other down on the machine's shared caches and memory; the overhead is the storage and the sampler)"
    )


def main(argv: list[str] | None = None) -> int:
    import optuna

    from uavtune.cli import main as cli
    from uavtune.session import Inputs, build_session
    from uavtune.synth.nadir import FlightSpec, write_flight
    from uavtune.tune.objective import Evaluator, find_truth

    ap = argparse.ArgumentParser(prog="python -m uavtune.benchmarks.tune_bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="12 trials, shorter flights")
    ap.add_argument("--rates", action="store_true", help="only the trials per minute (3.)")
    a = ap.parse_args(argv)
    trials = 12 if a.quick else 40
    work = Path(tempfile.mkdtemp(prefix="uavtune-tune-bench-"))
    if a.rates:
        _print_rates(work, a.quick)
        return 0
    poor = work / "poor.json"
    poor.write_text(json.dumps({"schema": 1, "pipeline": "groundspeed.corners", "params": POOR}))
    flights = []
    for k, kw in enumerate(UNSEEN):
        d = work / f"unseen{k}"
        write_flight(
            FlightSpec(width=960, height=540, n_frames=60 if a.quick else 120, **kw), d, video=True, codec="mp4v"
        )
        flights.append(d)

    def inputs(src: str) -> Inputs:
        if src.startswith("sample:"):
            return Inputs(source=src, pipeline="groundspeed.corners")
        d = Path(src).parent
        return Inputs(
            source=src,
            pipeline="groundspeed.corners",
            camera=str(d / "camera.json"),
            telemetry=str(d / "telemetry.csv"),
        )

    db = f"sqlite:///{work / 'tune.db'}"
    best = work / "best.json"
    t0 = time.perf_counter()
    cli(
        [
            "tune",
            "sample:nadir",
            "--pipeline",
            "groundspeed.corners",
            "--preset",
            str(poor),
            "--trials",
            str(trials),
            "--seed",
            "0",
            "--study",
            db,
            "--out",
            str(best),
            "--quiet",
            "--max-frames",
            "0",
        ]
    )
    wall = time.perf_counter() - t0
    from uavtune.pipelines import get_pipeline

    ps = get_pipeline("groundspeed.corners").param_set()
    sets = {
        "start": ps.resolve(POOR),
        "defaults": ps.defaults(),
        "tuned": ps.resolve(json.loads(best.read_text())["params"]),
    }
    print(
        f"uavtune tune benchmark: groundspeed.corners from a poor start, {trials} trials on sample:nadir "
        f"({wall:.0f} s), scored on every frame"
    )
    sources = ["sample:nadir"] + [str(d / "flight.mp4") for d in flights]
    print(f"  {'source':28s} " + "  ".join(f"{k + ' median / p95 %':>26s}" for k in sets))
    for src in sources:
        ev = Evaluator(build_session(inputs(src)), find_truth(src, None), max_frames=0)
        cells = []
        for params in sets.values():
            s = ev.evaluate(params)
            cells.append(f"{s.error_median:12.3f} / {s.error_p95:9.3f}")
        name = src if src.startswith("sample:") else Path(src).parent.name + " (unseen)"
        print(f"  {name:28s} " + "  ".join(f"{c:>26s}" for c in cells))

    storage = optuna.storages.RDBStorage(db)
    (summary,) = optuna.get_all_study_summaries(storage)
    done = [
        t
        for t in optuna.load_study(study_name=summary.study_name, storage=storage).trials
        if t.state.name == "COMPLETE" and "pipeline_s" in t.user_attrs
    ]
    over = [(t.duration.total_seconds() - t.user_attrs["pipeline_s"]) / t.duration.total_seconds() for t in done]
    print(
        f"  per-trial overhead (wall - pipeline time) / wall: median {statistics.median(over):.1%} "
        f"over {len(done)} trials"
    )

    _print_rates(work, a.quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
