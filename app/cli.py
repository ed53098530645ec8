"""The command line, uavtune's public interface. Exit codes: 0 ok, 2 bad input, 1 a bug."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from uavtune.errors import Interrupted, UserError, check_output_path, check_outputs_apart, make_output_folder


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other bad input (the usage is in --help)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def _port(text: str) -> int:
    """argparse type: a TCP port 0..65535 (0: any free one)."""
    try:
        v = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number (expected 0..65535)") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{text} is out of range (expected 0..65535)")
    return v


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="uavtune", description="A browser workbench for the vision pipelines of small UAVs.")
    sub = ap.add_subparsers(dest="cmd")

    sv = sub.add_parser("serve", help="the GUI (default: the bundled sample)")
    sv.add_argument("source", nargs="?", help="video, image folder, image or sample:NAME")
    _inputs(sv, source=False)
    sv.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    sv.add_argument("--port", type=_port, default=8080, help="port (default 8080, or the next free one)")
    sv.add_argument(
        "--allow",
        action="append",
        default=[],
        metavar="DIR",
        help="a folder the GUI may open files from (repeatable; the samples and the current folder are always allowed)",
    )
    sv.add_argument("--token", metavar="VALUE", help="the launch token (default: a new random one each start)")
    sv.add_argument(
        "--no-token", action="store_true", help="no launch token (loopback --host only; any local user can connect)"
    )
    sv.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="ORIGIN",
        help="another origin whose pages may connect, e.g. http://192.168.1.20:8080 (repeatable)",
    )
    sv.add_argument(
        "--max-upload-mb",
        type=float,
        default=500.0,
        metavar="MB",
        help="the largest video, image or preset the browser may upload (default 500 MB)",
    )

    rn = sub.add_parser("run", help="process a whole source without the GUI")
    rn.add_argument("source", help="video, image folder, image, ROS bag / MCAP (the 'ros' extra) or sample:NAME")
    _inputs(rn, source=True)
    rn.add_argument("--csv", metavar="OUT", help="write one row per processed frame (per track for neighbours)")
    rn.add_argument("--rrd", metavar="OUT", help="record to a Rerun file")
    rn.add_argument(
        "--rrd-jpeg-quality",
        type=int,
        metavar="Q",
        help="JPEG quality of the frames in the recording (1-100; default: the recorder's, 75)",
    )
    rn.add_argument(
        "--rrd-image-every",
        type=int,
        metavar="N",
        help="log the frame image every Nth frame only (overlays and metrics every frame)",
    )
    rn.add_argument(
        "--rrd-video",
        choices=["auto", "jpeg", "reference"],
        help="auto: reference a video file whose codec Rerun decodes, and log an image folder's "
        "JPEG files as they are; jpeg: encode every frame as JPEG; reference: insist on "
        "referencing the video",
    )
    rn.add_argument("--quiet", action="store_true", help="no progress bar, no summary")

    bt = sub.add_parser("batch", help="run one preset over many flights; a summary table and an HTML report")
    bt.add_argument(
        "inputs", nargs="+", metavar="INPUT", help="videos, image folders, folders to search, manifest CSVs"
    )
    bt.add_argument("--pipeline", metavar="N", help="pipeline name (or from the preset)")
    bt.add_argument("--preset", metavar="F", help="a preset file (JSON) for every flight")
    bt.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    bt.add_argument("--out", required=True, metavar="DIR", help="output folder: DIR/<flight>/result.csv, summary")
    bt.add_argument("--jobs", type=int, default=1, metavar="K", help="worker processes (local engine; default 1)")
    bt.add_argument("--engine", choices=["local", "ray"], default="local")
    bt.add_argument("--address", metavar="A", help="ray: 'auto' (a running cluster) or ray://HOST:PORT")
    bt.add_argument("--altitude", type=float, metavar="M", help="height for flights without their own or telemetry")
    bt.add_argument("--camera", metavar="F", help="camera file for flights without their own")
    bt.add_argument("--fps", type=float, metavar="F", help="frame rate (overrides the containers')")
    bt.add_argument("--rrd", action="store_true", help="also record each flight to DIR/<flight>/result.rrd")
    bt.add_argument("--quiet", action="store_true", help="no progress bar, no summary line")

    from uavtune.tune.command import add_parser as add_tune

    add_tune(sub)

    pr = sub.add_parser("presets", help="list, show or validate presets")
    pr.add_argument("action", choices=["list", "show", "validate"])
    pr.add_argument(
        "file", nargs="?", help="show, validate: a preset file or name; list: a folder (default: yours and the shipped)"
    )

    pa = sub.add_parser("params", help="the parameter table of a pipeline")
    pa.add_argument("name", nargs="?")

    sm = sub.add_parser("samples", help="list / rebuild the bundled samples")
    sm.add_argument(
        "--regenerate",
        action="store_true",
        help="render the samples anew (into the source checkout, or into --out DIR)",
    )
    sm.add_argument("--out", metavar="DIR", help="with --regenerate: the folder to write the samples into")

    be = sub.add_parser("bench", help="benchmarks that print figures")
    be.add_argument(
        "what",
        choices=[
            "groundspeed",
            "runway",
            "neighbours",
            "detector",
            "record",
            "gui",
            "soak",
            "telemetry",
            "batch",
            "tune",
        ],
    )
    be.add_argument("--quick", action="store_true", help="fewer, shorter flights")
    be.add_argument("--minutes", type=float, metavar="M", help="soak: how long to drive the workbench (default 30)")

    vw = sub.add_parser("view", help="serve Rerun's web viewer for a recording")
    vw.add_argument("file", metavar="FILE.rrd", help="a recording made by `uavtune run --rrd` or the GUI")
    vw.add_argument("--spawn", action="store_true", help="the native viewer instead, where installed")
    vw.add_argument(
        "--port",
        type=_port,
        default=9090,
        help="the web viewer's port on 127.0.0.1, or the next free one (default 9090)",
    )
    return ap


def _inputs(p: argparse.ArgumentParser, source: bool) -> None:
    p.add_argument("--pipeline", metavar="N", help="pipeline name (see `uavtune params`)")
    p.add_argument("--preset", metavar="F", help="a preset file (JSON)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one parameter (repeatable)",
    )
    p.add_argument("--camera", metavar="F", help="camera file: JSON, OpenCV YAML or ROS camera_info")
    g = p  # --altitude with --telemetry: the height from --altitude, everything else from the log
    g.add_argument(
        "--altitude", type=float, metavar="M", help="height above ground, metres (with --telemetry: replaces the log's)"
    )
    g.add_argument(
        "--telemetry",
        metavar="F",
        help="telemetry CSV (t_s,altitude_m[,roll_deg,pitch_deg,yaw_deg]) or a flight log, recognised by content: "
        "DJI .SRT (found beside DJI_xxxx.MP4 without this flag), PX4 .ulg, ArduPilot .bin/.log/.tlog",
    )
    p.add_argument(
        "--telemetry-offset",
        metavar="S|auto",
        help="the log time of the video's first frame, seconds (default 0); auto: found by correlating "
        "the estimated speed with the log's (run only)",
    )
    p.add_argument(
        "--fps", type=float, metavar="F", help="frame rate (overrides the container; needed for image folders)"
    )
    p.add_argument("--image-topic", metavar="T", help="ROS bag / MCAP source: the image topic (when it holds several)")
    p.add_argument(
        "--telemetry-topic", metavar="T", help="ROS bag / MCAP source: the odometry / pose / NavSatFix topic"
    )
    p.add_argument("--reference", metavar="IMG", help="runway: the reference image")
    p.add_argument("--runway", metavar="F", help="runway: the runway JSON of the reference")
    p.add_argument("--model", metavar="F.onnx", help="neighbours: the ONNX detector")


def _session_inputs(a):
    from uavtune.session import Inputs

    return Inputs.from_args(a)


def _check_recording_options(a) -> None:
    """The --rrd-* options, named as given, before anything is opened or processed: each only
    with --rrd (else it would be ignored), in its range (the recorder checks the same)."""
    given = {
        "--rrd-video": a.rrd_video,
        "--rrd-jpeg-quality": a.rrd_jpeg_quality,
        "--rrd-image-every": a.rrd_image_every,
    }
    if a.rrd is None:
        for flag, value in given.items():
            if value is not None:
                raise UserError(f"{flag} {value}: only with --rrd (it sets how the recording is made)")
    if a.rrd_jpeg_quality is not None and not 1 <= a.rrd_jpeg_quality <= 100:
        raise UserError(f"--rrd-jpeg-quality {a.rrd_jpeg_quality}: expected an integer 1..100")
    if a.rrd_image_every is not None and a.rrd_image_every < 1:
        raise UserError(f"--rrd-image-every {a.rrd_image_every}: expected an integer >= 1")


def cmd_run(a) -> int:
    """``uavtune run``; FFmpeg's messages about a damaged video said in one line at the end."""
    from uavtune.io.ffmpeg_log import ffmpeg_summarised

    said: list[str] = []
    try:
        with ffmpeg_summarised(str(a.source), said.append):
            return _run(a)
    finally:
        for line in said:
            print(f"uavtune: warning: {line}", file=sys.stderr)


def _run(a) -> int:
    from uavtune.families import family_for
    from uavtune.process import process
    from uavtune.progress import Progress
    from uavtune.session import build_session

    if a.fps is not None and not a.fps > 0:
        raise UserError(f"--fps {a.fps}: expected a frame rate > 0")
    csv_path = check_output_path(a.csv, "--csv") if a.csv is not None else None
    rrd_path = check_output_path(a.rrd, "--rrd") if a.rrd is not None else None
    _check_recording_options(a)
    sess = build_session(_session_inputs(a))
    check_outputs_apart({"--csv": csv_path, "--rrd": rrd_path}, sess.input_files())
    family = family_for(sess.pipeline_name)
    if csv_path is not None and family.csv_columns is None:
        raise UserError(f"--csv: pipeline {sess.pipeline_name} has no CSV columns (no result family covers it)")
    from uavtune.logtruth import TRUTH_COLUMNS, TruthLog, auto_offset

    if sess.offset_auto:
        bar0 = Progress(len(sess.source), label="offset", enabled=None if not a.quiet else False)
        try:
            fit = auto_offset(sess, family, bar0)
        finally:
            bar0.close()
        if not a.quiet:
            print(f"{sess.telemetry.path}: {fit.describe()}", file=sys.stderr)
    truth = TruthLog(sess, family)
    if truth.enabled and sess.telemetry_origin == "found beside the video" and not a.quiet:
        print(f"telemetry: {sess.telemetry.path} (found beside the video)", file=sys.stderr)
    if sess.telemetry is not None and sess.telemetry.notes and not a.quiet:
        print(f"{sess.telemetry.path}: " + "; ".join(sess.telemetry.notes), file=sys.stderr)

    recorder = None
    if rrd_path is not None:
        try:
            from uavtune.record.recorder import Recorder
        except ImportError:
            raise UserError("--rrd: recording is not available in this build") from None
        # the recorder owns its defaults and checks the values (one-line errors)
        opts = {
            k: v for k, v in (("jpeg_quality", a.rrd_jpeg_quality), ("image_every", a.rrd_image_every)) if v is not None
        }
        recorder = Recorder(sess, rrd_path, video=a.rrd_video or "auto", **opts)

    bar = Progress(len(sess.source), label=sess.pipeline_name, enabled=None if not a.quiet else False)
    try:
        n_low = 0  # frames where the log's height is under MIN_LOG_HEIGHT_M (no metric speed there)
        n_dropped = 0  # detector boxes no frame can hold (non-finite, far off-image): not tracked, not in the CSV
        log_height = sess.telemetry is not None and "altitude_m" in sess.telemetry.columns

        def on_result(frame, res) -> None:
            nonlocal n_low, n_dropped
            n_dropped += getattr(res, "dropped_boxes", 0)
            if log_height and frame.telemetry is not None and frame.telemetry.altitude_m is None:
                n_low += 1
            truth.add(frame, res)

        stats = process(
            sess,
            csv_path=csv_path,
            recorder=recorder,
            on_frame=bar.update,
            on_result=on_result,
            extra_columns=TRUTH_COLUMNS if truth.enabled else (),
            extra_cells=(lambda frame: truth.cells(frame.t)) if truth.enabled else None,
        )
    finally:
        bar.close()
    if not a.quiet:
        msg = f"{stats.frames} frames processed, {stats.estimates} {family.ok_words}"
        if stats.skipped:
            msg += f", {stats.skipped} corrupt frame(s) skipped"
        if n_low:
            msg += f", {n_low} with the log's height under 0.5 m (no metric speed)"
        if n_dropped:
            msg += f", {n_dropped} implausible detector box(es) dropped (non-finite or off the image)"
        if csv_path:
            msg += f"; CSV: {csv_path}"
        if rrd_path:
            msg += f"; Rerun: {rrd_path}"
        print(msg, file=sys.stderr)
        if truth.summarised:
            print(truth.summary(), file=sys.stderr)
    elif stats.skipped:
        print(f"uavtune: warning: {stats.skipped} corrupt frame(s) skipped", file=sys.stderr)
    if stats.missing_at_end:
        n = stats.frames + stats.skipped
        print(
            f"uavtune: warning: {a.source}: the video ends after {n} frames but its container declares "
            f"{n + stats.missing_at_end}: the last {stats.missing_at_end} could not be decoded "
            "(a cut or damaged file?)",
            file=sys.stderr,
        )
    if stats.frames == 0:
        raise UserError(f"{a.source}: no frame could be decoded")
    return 0


def cmd_batch(a) -> int:
    from uavtune.batch import run_batch
    from uavtune.batch.work import Job
    from uavtune.io.sources import _check_fps
    from uavtune.session import check_parameters, given_source

    for spec in a.inputs:
        given_source(spec, "INPUT", "a video, an image folder, a folder of flights or a manifest CSV")
    _check_fps(a.fps, "--fps")  # checked once here, not once per flight
    from uavtune.io.telemetry import MAX_ALTITUDE_M

    if a.altitude is not None and not (0 < a.altitude < MAX_ALTITUDE_M):
        raise UserError(f"--altitude {a.altitude:g}: expected a height above ground in (0, {MAX_ALTITUDE_M:.0f}) m")
    from uavtune.io.presets import preset_arg

    a.preset = preset_arg(a.preset)
    if a.preset and not Path(a.preset).is_file():
        raise UserError(f"--preset {a.preset}: file not found")
    check_parameters(a.pipeline, a.preset, a.overrides)  # once, before any flight
    job = Job(
        pipeline=a.pipeline,
        preset=a.preset,
        overrides=tuple(a.overrides),
        altitude=a.altitude,
        camera=a.camera,
        fps=a.fps,
        rrd=a.rrd,
    )
    return run_batch(a.inputs, job, a.out, jobs=a.jobs, engine=a.engine, address=a.address, quiet=a.quiet)


def cmd_tune(a) -> int:
    from uavtune.tune.command import tune_command

    return tune_command(a)


def cmd_params(a) -> int:
    import uavtune.pipelines as pipelines

    if not a.name:
        for name, cls in sorted(pipelines.REGISTRY.items()):
            print(f"{name:24s} {cls.title}")
        return 0
    try:
        cls = pipelines.get_pipeline(a.name)
    except pipelines.UnknownPipeline as e:
        raise UserError(str(e)) from None
    print(f"{cls.name}: {cls.title}\n")
    print(cls.param_set().table())
    from uavtune.session import DEFAULT_FILE_PARAMS, DEFAULT_FILES

    for (name, key), extra in DEFAULT_FILE_PARAMS.items():
        if name == cls.name:
            print(
                f"\nWith the app's default {key} ({DEFAULT_FILES[(name, key)].name}, used when no {key} is given): "
                + ", ".join(f"{k} = {v}" for k, v in extra.items())
                + " unless a preset or --set says otherwise."
            )
    return 0


def cmd_presets(a) -> int:
    from uavtune.io.presets import list_presets, load_preset, preset_arg, preset_to_json

    if a.file is not None and not a.file.strip():
        raise UserError(f"presets {a.action} '': empty, expected a {'folder' if a.action == 'list' else 'preset file'}")
    if a.action == "list":  # a folder given: its presets (list_presets says when it is none)
        for p in list_presets(a.file) if a.file is not None else list_presets():
            try:
                pr = load_preset(p)
                print(f"{p.name:36s} {pr.pipeline:22s} {pr.note}")
            except UserError as e:
                print(f"{p.name:36s} INVALID: {e}")
        return 0
    if not a.file:
        raise UserError(f"presets {a.action}: expected a preset file")
    path = Path(preset_arg(a.file))
    pr = load_preset(path)
    if a.action == "show":
        print(preset_to_json(pr.pipeline, pr.params, pr.note), end="")
    else:
        print(f"{path}: valid preset for {pr.pipeline} ({len(pr.params)} parameters set)")
    return 0


def cmd_samples(a) -> int:
    from uavtune.synth import samples

    root = None
    if a.out is not None and not a.regenerate:
        raise UserError("samples --out DIR: only with --regenerate")
    if a.regenerate:
        root = make_output_folder(a.out, "--out", "the samples") if a.out is not None else samples.SAMPLES_DIR
        if a.out is None and not samples.in_checkout():
            raise UserError(
                "samples --regenerate: the bundled samples are part of the installed package; "
                "pass --out DIR to render them into a folder of yours"
            )
        for p in samples.regenerate(samples_dir=root):
            print(f"regenerated {p}")
    for s in samples.list_samples(root):
        print(f"sample:{s['name']:12s} {s.get('pipeline', ''):22s} {s.get('description', '')}")
    return 0


def cmd_serve(a) -> int:
    from uavtune.gui.server import serve

    if str(a.telemetry_offset or "").strip().lower() == "auto":
        raise UserError("--telemetry-offset auto is for `uavtune run`; the workbench takes seconds (run prints them)")
    _check_host(a.host)
    return serve(
        _session_inputs(a),
        host=a.host,
        port=a.port,
        allow=a.allow,
        token=a.token,
        no_token=a.no_token,
        allow_origin=a.allow_origin,
        max_upload_mb=a.max_upload_mb,
    )


def _check_host(host: str) -> None:
    """UserError unless ``host`` is an address this machine can bind (checked before the server
    starts, so a bad one fails at once instead of after every port is tried)."""
    import socket

    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError, ValueError) as e:
        why = getattr(e, "strerror", None) or e
        raise UserError(f"--host {host}: not an address or a known host name ({why})") from None
    errors = []
    for family, _, _, _, addr in infos:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            try:
                s.bind((addr[0], 0))
                return
            except OSError as e:
                errors.append(e.strerror or str(e))
    raise UserError(f"--host {host}: not an address of this machine ({errors[0] if errors else 'nothing to bind'})")


#: benchmark modules of uavtune.benchmarks (each also runs as ``python -m uavtune.benchmarks.NAME``)
BENCH_MODULES = {
    "runway": "runway_bench",
    "neighbours": "neighbours_bench",
    "detector": "detector_eval",
    "record": "record_bench",
    "gui": "gui_latency",
    "soak": "gui_soak",
    "telemetry": "telemetry_bench",
    "batch": "batch_bench",
    "tune": "tune_bench",
}


def cmd_bench(a) -> int:
    if a.what == "groundspeed":
        from uavtune.benchmarks.groundspeed_bench import bench_groundspeed

        return bench_groundspeed(quick=a.quick)
    import importlib.util
    import runpy

    module = f"uavtune.benchmarks.{BENCH_MODULES[a.what]}"
    spec = importlib.util.find_spec(module)
    argv0 = sys.argv
    quick = a.quick and "--quick" in Path(spec.origin).read_text()
    if a.minutes is not None and a.what != "soak":
        raise UserError(f"--minutes is for `uavtune bench soak`, not {a.what}")
    sys.argv = (
        [module] + (["--quick"] if quick else []) + (["--minutes", str(a.minutes)] if a.minutes is not None else [])
    )
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as e:
        return int(e.code or 0) if not isinstance(e.code, str) else 1
    finally:
        sys.argv = argv0
    return 0


def cmd_view(a) -> int:
    from uavtune.errors import check_input_file
    from uavtune.record.viewer import view

    check_input_file(a.file)  # a FIFO or a device would block the viewer's reader
    return view(a.file, spawn=a.spawn, port=a.port)


COMMANDS = {
    "run": cmd_run,
    "params": cmd_params,
    "presets": cmd_presets,
    "samples": cmd_samples,
    "serve": cmd_serve,
    "bench": cmd_bench,
    "view": cmd_view,
    "batch": cmd_batch,
    "tune": cmd_tune,
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = _parser()
    if not argv:
        argv = ["serve"]
    a = ap.parse_args(argv)
    from uavtune.errors import install_signal_handlers, remove_live_temps, restore_signal_handlers
    from uavtune.io.limits import set_opencv_limit

    set_opencv_limit()
    # the recorder's file sink logs its own write errors (a full disk) in several lines; the
    # recorder reports them in one
    os.environ.setdefault("RUST_LOG", "off")
    from uavtune.process import quiet_opencv

    quiet_opencv()
    if a.cmd is None:
        ap.print_help()
        return 2
    old_handlers = install_signal_handlers()
    try:
        return COMMANDS[a.cmd](a) or 0
    except UserError as e:
        print(f"uavtune: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("uavtune: interrupted", file=sys.stderr)
        return 130
    except Interrupted as e:
        print(f"uavtune: stopped by {e.name}", file=sys.stderr)
        return e.exit_code
    except BrokenPipeError:
        return 0
    except OSError as e:
        if e.filename is None:  # not about a file the user named: a bug, with its traceback
            raise
        print(f"uavtune: error: {e.filename}: {e.strerror or e}", file=sys.stderr)
        return 2
    finally:
        remove_live_temps()
        restore_signal_handlers(old_handlers)


if __name__ == "__main__":
    sys.exit(main())
