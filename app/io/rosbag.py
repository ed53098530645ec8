"""ROS 1 bags, ROS 2 bags (a folder with ``metadata.yaml``, or its ``.db3`` / ``.mcap`` file) and
MCAP files via ``rosbags`` (the ``ros`` extra): an image topic as the frame source, its
``camera_info`` as the camera, odometry / pose / NavSatFix (and a downward Range) as telemetry.

Topics by type:

* frames: ``sensor_msgs/Image`` (``bgr8``, ``rgb8``, ``mono8``, ``bgra8``, ``rgba8``, ``mono16``)
  or ``sensor_msgs/CompressedImage`` (JPEG / PNG). Frame time: the message's header stamp, from
  the first image's; random access by that stamp, so the workbench can scrub.
* camera: ``sensor_msgs/CameraInfo`` (``K``, ``D``, width, height; the first message).
* telemetry: ``nav_msgs/Odometry`` (position, orientation; the twist is in the child frame and is
  rotated into the parent frame), ``geometry_msgs/PoseStamped`` (velocity by differencing the
  positions), ``sensor_msgs/NavSatFix`` (latitude, longitude; velocity from the track as for a
  DJI file), ``sensor_msgs/Range`` (the height above the ground, when present).

Conventions: the world frame is taken as REP-103 ENU (x east, y north, z up), so the height is
the position's z in the odometry's frame unless a Range topic is there, the velocity north / east
is the parent frame's y / x, and the yaw from north is 90 deg minus the ENU yaw. The telemetry's
clock is the image topic's: log time 0 = the first frame (``--telemetry-offset`` 0).

With several topics of a kind, ``--image-topic`` / ``--telemetry-topic`` choose; the error lists
what the bag holds.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np

from uavtune.errors import UserError
from uavtune.pipelines.base import Frame

EXTRA = "ros"
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
TELEMETRY_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped", "sensor_msgs/msg/NavSatFix")
RANGE_TYPES = ("sensor_msgs/msg/Range",)


def is_bag(path: str | os.PathLike) -> bool:
    """A ROS 1 bag, a ROS 2 bag folder / storage file, or an MCAP file, by content."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    try:
        with open(p, "rb") as f:
            head = f.read(16)
    except OSError:
        return False
    return (
        head.startswith(b"#ROSBAG V2.0")
        or head.startswith(b"\x89MCAP0\r\n")
        or (head.startswith(b"SQLite format 3") and p.suffix == ".db3")
    )


def _norm(msgtype: str) -> str:
    return msgtype if "/msg/" in msgtype else msgtype.replace("/", "/msg/", 1)


class Bag:
    """An open bag: its topics by type, message reading and deserialisation."""

    def __init__(self, path: str | os.PathLike):
        self.path = os.fspath(path)
        try:
            from rosbags.highlevel import AnyReader
            from rosbags.typesys import Stores, get_typestore
        except ImportError:
            raise UserError(
                f"{self.path}: reading ROS bags needs the '{EXTRA}' extra (pip install 'uavtune[{EXTRA}]')"
            ) from None
        p = Path(self.path)
        ros1 = p.suffix == ".bag"
        store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        try:
            self.reader = AnyReader([p], default_typestore=store)
            self.reader.open()
        except Exception as e:  # rosbags raises its own errors and plain ones on damaged files
            raise UserError(f"{self.path}: not a readable ROS bag ({type(e).__name__}: {e})") from None
        self.topics = {c.topic: _norm(c.msgtype) for c in self.reader.connections}

    def holds(self) -> str:
        return ", ".join(f"{t} ({m.rsplit('/', 1)[-1]})" for t, m in sorted(self.topics.items())) or "no topics"

    def choose(self, types: tuple[str, ...], wanted: str | None, what: str, flag: str, required: bool = True):
        cands = [t for t, m in self.topics.items() if m in types]
        if wanted:
            if wanted not in self.topics:
                raise UserError(f"{self.path}: no topic {wanted!r} ({flag}); the bag holds {self.holds()}")
            if self.topics[wanted] not in types:
                raise UserError(f"{self.path}: topic {wanted!r} is a {self.topics[wanted]}, not {what}")
            return wanted
        if len(cands) == 1:
            return cands[0]
        if not cands:
            if required:
                raise UserError(f"{self.path}: no {what} topic; the bag holds {self.holds()}")
            return None
        raise UserError(f"{self.path}: several {what} topics ({', '.join(sorted(cands))}): choose one with {flag}")

    def messages(self, topic: str, start: int | None = None, stop: int | None = None):
        conns = [c for c in self.reader.connections if c.topic == topic]
        for conn, ts, raw in self.reader.messages(connections=conns, start=start, stop=stop):
            yield ts, self.reader.deserialize(raw, conn.msgtype)

    def close(self) -> None:
        try:
            self.reader.close()
        except Exception:
            pass


def _stamp(msg, ts: int) -> int:
    """The header stamp in ns (ROS 2 ``nanosec``, ROS 1 ``nsec``), else the bag's receive time."""
    h = getattr(msg, "header", None)
    if h is not None:
        s = h.stamp
        ns = int(s.sec) * 1_000_000_000 + int(getattr(s, "nanosec", getattr(s, "nsec", 0)))
        if ns > 0:
            return ns
    return int(ts)


def decode_image(msg, where: str) -> np.ndarray:
    """A ROS image message as BGR uint8."""
    if hasattr(msg, "format"):  # CompressedImage
        img = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise UserError(f"{where}: a compressed image ({msg.format}) that cannot be decoded")
        return img
    enc = msg.encoding.lower()
    h, w = int(msg.height), int(msg.width)
    data = np.frombuffer(bytes(msg.data), np.uint8)
    ch = {"bgr8": 3, "rgb8": 3, "mono8": 1, "bgra8": 4, "rgba8": 4, "8uc1": 1, "8uc3": 3}.get(enc)
    if enc == "mono16":
        a = data.view(">u2" if msg.is_bigendian else "<u2").reshape(h, int(msg.step) // 2)[:, :w]
        return cv2.cvtColor((a >> 8).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    if ch is None:
        raise UserError(
            f"{where}: image encoding {msg.encoding!r} is not read (bgr8, rgb8, mono8, bgra8, rgba8, mono16)"
        )
    a = data.reshape(h, int(msg.step))[:, : w * ch].reshape(h, w, ch) if ch > 1 else data.reshape(h, -1)[:, :w]
    if enc in ("rgb8",):
        return cv2.cvtColor(a, cv2.COLOR_RGB2BGR)
    if enc in ("bgra8",):
        return cv2.cvtColor(a, cv2.COLOR_BGRA2BGR)
    if enc in ("rgba8",):
        return cv2.cvtColor(a, cv2.COLOR_RGBA2BGR)
    if ch == 1:
        return cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_GRAY2BGR)
    return np.ascontiguousarray(a)


def camera_from_info(msg):
    from uavtune.pipelines.camera import CameraModel

    k = [float(v) for v in (msg.k if hasattr(msg, "k") else msg.K)]
    d = [float(v) for v in (msg.d if hasattr(msg, "d") else msg.D)][:5]
    d += [0.0] * (5 - len(d))
    return CameraModel(int(msg.width), int(msg.height), k[0], k[4], k[2], k[5], tuple(d))


def quat_rpy_deg(x, y, z, w) -> tuple[float, float, float]:
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def rotate(q, v) -> np.ndarray:
    """Rotate vector ``v`` by the unit quaternion ``q`` = (x, y, z, w)."""
    x, y, z, w = q
    u = np.array([x, y, z])
    v = np.asarray(v, np.float64)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def bag_telemetry(bag: Bag, topic: str, t0_ns: int, range_topic: str | None = None):
    """The telemetry table of ``topic`` on the image topic's clock (log time 0 = ``t0_ns``)."""
    from uavtune.io.flightlog import Track, metres_per_degree
    from uavtune.io.telemetry import TelemetryTable

    kind = bag.topics[topic]
    rows = []
    for ts, m in bag.messages(topic):
        t = (_stamp(m, ts) - t0_ns) / 1e9
        if kind.endswith("Odometry"):
            p, o = m.pose.pose.position, m.pose.pose.orientation
            q = (o.x, o.y, o.z, o.w)
            vw = rotate(q, (m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z))
            rows.append((t, p.x, p.y, p.z, *quat_rpy_deg(*q), vw[1], vw[0]))
        elif kind.endswith("PoseStamped"):
            p, o = m.pose.position, m.pose.orientation
            rows.append((t, p.x, p.y, p.z, *quat_rpy_deg(o.x, o.y, o.z, o.w), np.nan, np.nan))
        else:  # NavSatFix
            rows.append((t, m.latitude, m.longitude, m.altitude, np.nan, np.nan, np.nan, np.nan, np.nan))
    if len(rows) < 2:
        raise UserError(f"{bag.path}: topic {topic!r} has {len(rows)} message(s): too few for telemetry")
    a = np.asarray(rows, np.float64)
    a = a[np.argsort(a[:, 0], kind="stable")]
    a = a[np.concatenate(([True], np.diff(a[:, 0]) > 0))]
    t = a[:, 0]
    cols: dict[str, np.ndarray] = {}
    notes: list[str] = []
    track = None
    if kind.endswith("NavSatFix"):
        lat0, lon0 = a[0, 1], a[0, 2]
        mn, me = metres_per_degree(lat0)
        track = Track(t, (a[:, 1] - lat0) * mn, (a[:, 2] - lon0) * me, 0.0)
        cols.update(lat_deg=a[:, 1], lon_deg=a[:, 2])
        cols["vn_mps"], cols["ve_mps"] = track.velocity(t)
        height_ref = "none: a NavSatFix altitude is above the ellipsoid"
    else:
        east, north = a[:, 1], a[:, 2]
        cols.update(north_m=north, east_m=east, altitude_m=a[:, 3], roll_deg=a[:, 4], pitch_deg=-a[:, 5])
        cols["yaw_deg"] = (90.0 - a[:, 6] + 180.0) % 360.0 - 180.0
        height_ref = f"the position's z in the frame of {topic} (taken as above the ground)"
        if np.isfinite(a[:, 7]).all():
            cols["vn_mps"], cols["ve_mps"] = a[:, 7], a[:, 8]
        else:
            track = Track(t, north, east, 0.0)
            cols["vn_mps"], cols["ve_mps"] = track.velocity(t)
            notes.append(f"velocity from differencing {topic}'s positions")
    if range_topic:
        rr = [((_stamp(m, ts) - t0_ns) / 1e9, m.range) for ts, m in bag.messages(range_topic)]
        if len(rr) >= 2:
            r = np.asarray(sorted(rr), np.float64)
            cols["altitude_m"] = np.interp(t, r[:, 0], r[:, 1])
            height_ref = f"above the ground: the range of {range_topic}"
    tab = TelemetryTable(f"{bag.path} [{topic}]", t, cols)
    tab.kind, tab.height_ref, tab.notes = "rosbag", height_ref, notes
    if track is not None:
        tab.velocity = track.velocity
    return tab


class BagSource:
    """Frames of one image topic of a bag (the frame-source contract of uavtune.io.sources)."""

    kind = "bag"

    def __init__(self, path: str, *, image_topic: str | None = None, fps: float | None = None):
        self.path = self.spec = os.fspath(path)
        self.bag = Bag(path)
        self.topic = self.bag.choose(IMAGE_TYPES, image_topic, "image", "--image-topic")
        stamps = [(_stamp(m, ts), ts) for ts, m in self.bag.messages(self.topic)]
        if not stamps:
            raise UserError(f"{self.path}: topic {self.topic!r} has no images")
        self._stamps = stamps
        self.t0_ns = stamps[0][0]
        self.times = [(s - self.t0_ns) / 1e9 for s, _ in stamps]
        first = self._decode(0)
        self.height, self.width = first.shape[:2]
        span = self.times[-1] - self.times[0]
        self.fps = fps or ((len(stamps) - 1) / span if span > 0 else 30.0)
        self.skipped = 0
        self.skipped_indices: list[int] = []

    def files_read(self) -> dict[str, str]:
        """The bag, and every file of it when it is a folder (a ROS 2 bag: metadata and storage)."""
        out = {"source": self.path}
        p = Path(self.path)
        if p.is_dir():
            out.update({f"file {f.name} of the source bag": str(f) for f in sorted(p.iterdir()) if f.is_file()})
        return out

    @property
    def frame_size(self) -> tuple[int, int]:
        return self.width, self.height

    @property
    def length_exact(self) -> bool:
        return True

    def __len__(self) -> int:
        return len(self._stamps)

    def _decode(self, index: int) -> np.ndarray:
        ts = self._stamps[index][1]
        for _, m in self.bag.messages(self.topic, start=ts, stop=ts + 1):
            return decode_image(m, f"{self.path} [{self.topic}] image {index}")
        raise UserError(f"{self.path}: image {index} of {self.topic!r} can no longer be read")

    def read(self, index: int) -> Frame:
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(f"{self.path}: frame {index} is outside 0..{len(self) - 1}")
        return Frame(index, self.times[index], self._decode(index))

    def __iter__(self):
        for i, (_, m) in enumerate(self.bag.messages(self.topic)):
            if i >= len(self):
                break
            yield Frame(i, self.times[i], decode_image(m, f"{self.path} [{self.topic}] image {i}"))

    def camera(self):
        """The camera of the bag's camera_info topic (None without one)."""
        topic = self.bag.choose(INFO_TYPES, None, "camera_info", "--camera", required=False)
        if topic is None:
            return None
        for _, m in self.bag.messages(topic):
            return camera_from_info(m)
        return None

    def telemetry(self, topic: str | None = None):
        t = self.bag.choose(TELEMETRY_TYPES, topic, "odometry / pose / NavSatFix", "--telemetry-topic", required=False)
        if t is None:
            return None
        rng = self.bag.choose(RANGE_TYPES, None, "range", "--telemetry-topic", required=False)
        return bag_telemetry(self.bag, t, self.t0_ns, rng)

    def close(self) -> None:
        self.bag.close()
