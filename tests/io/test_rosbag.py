"""ROS 2 bags (sqlite3) and MCAP files written here with rosbags' own writer: a generated nadir
flight's frames as sensor_msgs/Image, its camera as CameraInfo and its motion as nav_msgs/Odometry
open as source + camera + telemetry with `uavtune run BAG` and no other flag."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the 'ros' extra (rosbags) is not installed")

from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from uavtune.cli import main  # noqa: E402
from uavtune.synth.nadir import FlightSpec, render_flight  # noqa: E402

FPS = 10.0
T0_NS = 1_700_000_000_000_000_000


def _header(ts, ns, frame="map"):
    return ts.types["std_msgs/msg/Header"](
        stamp=ts.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame
    )


def write_bag(path, storage, *, two_cameras=False):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    Image, Info, Odom = (
        ts.types[k] for k in ("sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "nav_msgs/msg/Odometry")
    )
    spec = FlightSpec(
        width=240,
        height=136,
        fps=FPS,
        n_frames=25,
        altitude_m=30.0,
        speed_mps=4.0,
        course_deg=90,
        hfov_deg=50.0,
        seed=4,
    )
    frames = list(render_flight(spec))
    from uavtune.synth.nadir import camera_for

    cam = camera_for(spec)
    with Writer(path, version=9, storage_plugin=storage) as w:
        c_img = w.add_connection("/camera/image_raw", Image.__msgtype__, typestore=ts)
        c_img2 = w.add_connection("/camera2/image_raw", Image.__msgtype__, typestore=ts) if two_cameras else None
        c_info = w.add_connection("/camera/camera_info", Info.__msgtype__, typestore=ts)
        c_odom = w.add_connection("/odom", Odom.__msgtype__, typestore=ts)
        for fr, _ in frames:
            ns = T0_NS + int(round(fr.t * 1e9))
            h = _header(ts, ns, "camera")
            img = Image(
                header=h,
                height=spec.height,
                width=spec.width,
                encoding="bgr8",
                is_bigendian=0,
                step=spec.width * 3,
                data=np.ascontiguousarray(fr.image).reshape(-1),
            )
            w.write(c_img, ns, ts.serialize_cdr(img, Image.__msgtype__))
            if c_img2 is not None:
                w.write(c_img2, ns, ts.serialize_cdr(img, Image.__msgtype__))
            roi = ts.types["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            )
            info = Info(
                header=h,
                height=spec.height,
                width=spec.width,
                distortion_model="plumb_bob",
                d=np.zeros(5),
                k=np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1.0]),
                r=np.eye(3).reshape(-1),
                p=np.zeros(12),
                binning_x=0,
                binning_y=0,
                roi=roi,
            )
            w.write(c_info, ns, ts.serialize_cdr(info, Info.__msgtype__))
        # odometry at 50 Hz: ENU, flying east at 4 m/s, 30 m up, nose east (ENU yaw 0)
        Pose, Twist = (
            ts.types["geometry_msgs/msg/PoseWithCovariance"],
            ts.types["geometry_msgs/msg/TwistWithCovariance"],
        )
        P, Q, V, T = (
            ts.types[k]
            for k in (
                "geometry_msgs/msg/Point",
                "geometry_msgs/msg/Quaternion",
                "geometry_msgs/msg/Vector3",
                "geometry_msgs/msg/Twist",
            )
        )
        for k in range(-10, 140):
            t = k / 50.0
            ns = T0_NS + int(round(t * 1e9))
            pose = ts.types["geometry_msgs/msg/Pose"](
                position=P(x=4.0 * t, y=0.0, z=30.0), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0)
            )
            tw = T(linear=V(x=4.0, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.0))
            od = Odom(
                header=_header(ts, ns, "map"),
                child_frame_id="base_link",
                pose=Pose(pose=pose, covariance=np.zeros(36)),
                twist=Twist(twist=tw, covariance=np.zeros(36)),
            )
            w.write(c_odom, ns, ts.serialize_cdr(od, Odom.__msgtype__))
    return path, frames, cam


@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP], ids=["sqlite3", "mcap"])
def test_bag_opens_as_source_camera_and_telemetry(tmp_path, capsys, storage):
    bag, frames, cam = write_bag(tmp_path / "flight_bag", storage)
    out = tmp_path / "o.csv"
    assert main(["run", str(bag), "--pipeline", "groundspeed.corners", "--csv", str(out)]) == 0
    err = capsys.readouterr().err
    rows = list(csv.DictReader(open(out)))
    assert len(rows) == len(frames)
    assert float(rows[10]["t_s"]) == pytest.approx(1.0)
    # metres need the camera_info's focal length (50 deg, not the 70 deg default) and the odometry's z
    est = np.array([float(r["speed_mps"]) for r in rows[1:]])
    assert np.median(np.abs(est - 4.0)) < 0.04
    assert float(rows[5]["truth_speed_mps"]) == pytest.approx(4.0)
    assert float(rows[5]["truth_altitude_m"]) == pytest.approx(30.0)
    # odometry flying east with the nose east: the truth in image axes points image-up (forward)
    assert float(rows[5]["truth_vy_mps"]) == pytest.approx(-4.0, abs=1e-6)
    assert "speed error median" in err


def test_bag_random_access_and_camera(tmp_path):
    from uavtune.io.rosbag import BagSource

    bag, frames, cam = write_bag(tmp_path / "b.mcap", StoragePlugin.MCAP)
    files = list(tmp_path.glob("b.mcap/*.mcap"))
    src = BagSource(str(files[0]))  # the storage file itself opens too
    assert len(src) == 25 and src.fps == pytest.approx(FPS)
    fr = src.read(17)
    assert fr.t == pytest.approx(1.7) and np.array_equal(fr.image, frames[17][0].image)
    c = src.camera()
    assert (c.width, c.height) == (240, 136) and c.fx == pytest.approx(cam.fx) and c.cy == pytest.approx(cam.cy)
    tel = src.telemetry()
    assert tel.at(1.0).altitude_m == pytest.approx(30.0) and tel.at(1.0).yaw_deg == pytest.approx(90.0)
    src.close()


def test_bag_with_two_image_topics_needs_the_flag(tmp_path, capsys):
    bag, _, _ = write_bag(tmp_path / "two", StoragePlugin.SQLITE3, two_cameras=True)
    assert main(["run", str(bag), "--pipeline", "groundspeed.corners", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--image-topic" in err and "/camera2/image_raw" in err
    assert main(["run", str(bag), "--pipeline", "groundspeed.corners", "--image-topic", "/nope", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "no topic '/nope'" in err and "/odom (Odometry)" in err
    assert (
        main(["run", str(bag), "--pipeline", "groundspeed.corners", "--image-topic", "/camera2/image_raw", "--quiet"])
        == 0
    )


def test_ros1_bag(tmp_path, capsys):
    """A ROS 1 bag (rosbags' rosbag1 writer, the Noetic types: Header.seq, CameraInfo.K / D)."""
    from rosbags.rosbag1 import Writer as Writer1

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    spec = FlightSpec(
        width=200, height=120, fps=FPS, n_frames=15, altitude_m=25.0, speed_mps=3.0, hfov_deg=55.0, seed=9
    )
    frames = list(render_flight(spec))
    from uavtune.synth.nadir import camera_for

    cam = camera_for(spec)
    path = tmp_path / "flight.bag"

    def header(ns, frame):
        return T["std_msgs/msg/Header"](
            seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame
        )

    with Writer1(path) as w:
        ci = w.add_connection("/cam/image", "sensor_msgs/msg/Image", typestore=ts)
        cc = w.add_connection("/cam/info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        co = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        for fr, _ in frames:
            ns = T0_NS + int(round(fr.t * 1e9))
            img = T["sensor_msgs/msg/Image"](
                header=header(ns, "cam"),
                height=120,
                width=200,
                encoding="bgr8",
                is_bigendian=0,
                step=600,
                data=np.ascontiguousarray(fr.image).reshape(-1),
            )
            w.write(ci, ns, ts.serialize_ros1(img, "sensor_msgs/msg/Image"))
            info = T["sensor_msgs/msg/CameraInfo"](
                header=header(ns, "cam"),
                height=120,
                width=200,
                distortion_model="plumb_bob",
                D=np.zeros(5),
                K=np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1.0]),
                R=np.eye(3).reshape(-1),
                P=np.zeros(12),
                binning_x=0,
                binning_y=0,
                roi=roi,
            )
            w.write(cc, ns, ts.serialize_ros1(info, "sensor_msgs/msg/CameraInfo"))
        G = {
            k: T[f"geometry_msgs/msg/{k}"]
            for k in ("Point", "Quaternion", "Vector3", "Twist", "Pose", "PoseWithCovariance", "TwistWithCovariance")
        }
        for k in range(-5, 40):
            t = k / 25.0
            ns = T0_NS + int(round(t * 1e9))
            # ENU, flying north at 3 m/s with the nose north (ENU yaw 90 deg): the body's twist is +x
            q = G["Quaternion"](x=0.0, y=0.0, z=math.sin(math.pi / 4), w=math.cos(math.pi / 4))
            pose = G["Pose"](position=G["Point"](x=0.0, y=3.0 * t, z=25.0), orientation=q)
            tw = G["Twist"](linear=G["Vector3"](x=3.0, y=0.0, z=0.0), angular=G["Vector3"](x=0.0, y=0.0, z=0.0))
            od = T["nav_msgs/msg/Odometry"](
                header=header(ns, "map"),
                child_frame_id="base",
                pose=G["PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=G["TwistWithCovariance"](twist=tw, covariance=np.zeros(36)),
            )
            w.write(co, ns, ts.serialize_ros1(od, "nav_msgs/msg/Odometry"))
    out = tmp_path / "o.csv"
    assert main(["run", str(path), "--pipeline", "groundspeed.corners", "--csv", str(out), "--quiet"]) == 0
    rows = list(csv.DictReader(open(out)))
    assert len(rows) == 15
    est = np.array([float(r["speed_mps"]) for r in rows[1:]])
    assert np.median(np.abs(est - 3.0)) < 0.05
    # the body's forward twist rotated into ENU: north 3 m/s, east 0
    assert float(rows[4]["truth_vn_mps"]) == pytest.approx(3.0, abs=1e-6)
    assert abs(float(rows[4]["truth_ve_mps"])) < 1e-6


def test_an_output_is_never_a_file_of_a_ros2_bag_folder(tmp_path, capsys):
    bag, _, _ = write_bag(tmp_path / "flight_bag", StoragePlugin.SQLITE3)
    kept = {p: p.read_bytes() for p in bag.iterdir()}
    storage = next(p for p in kept if p.suffix == ".db3")
    assert main(["run", str(bag), "--pipeline", "groundspeed.corners", "--csv", str(storage), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"is the file {storage.name} of the source bag of this run" in err and len(err.splitlines()) == 1, err
    assert {p: p.read_bytes() for p in bag.iterdir()} == kept
