"""The wire ROS 2 uses over Zenoh (``rmw_zenoh_cpp``), without a ROS 2 install.

Everything a node puts on the network is in the format ``rmw_zenoh``'s design notes describe
(``docs/design.md`` of ros2/rmw_zenoh), so a ROS 2 graph running ``rmw_zenoh_cpp`` sees the topics:

* **Topic key expression**: ``<domain_id>/<topic without its leading slash>/<DDS type
  name>/<type hash>``, e.g. ``0/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/RIHS01_…``.
* **Payload**: the message in CDR (little-endian, with its 4-byte encapsulation header), written
  and read by the ``rosbags`` typestore of ROS 2 Jazzy — the library that reads ROS 2 bags.
* **Attachment** of every sample: the publisher's sequence number (int64), the source timestamp
  (int64 nanoseconds since the epoch) and the publisher's 16-byte GID, serialised as
  zenoh-ext does (:class:`Attachment`).
* **Liveliness tokens**: ``@ros2_lv/<domain>/<session id>/<node id>/<entity id>/<kind>/<enclave>/
  <namespace>/<node name>[/<topic>/<type>/<hash>/<qos>]`` with ``/`` inside a name written ``%``
  (:func:`liveliness_key`); the kinds are ``NN`` (node), ``MP`` (publisher), ``MS`` (subscription).

Nothing here was run against a ROS 2 graph (no ROS 2 install is available where this was built):
the formats follow the design document and every message is decoded with ``rosbags`` in the tests.

Stamps are seconds since the epoch (as ROS 2's system clock): nodes on one host share it; nodes on
several hosts need synchronised clocks (chrony / NTP) for the age limits to mean anything.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import NvpHriError


class WireError(NvpHriError):
    """A sample that is not what its key expression says (bad CDR, a missing attachment)."""


# -- types, CDR ----------------------------------------------------------------------------------------
@lru_cache(maxsize=1)
def typestore():
    """The ``rosbags`` typestore of ROS 2 Jazzy (message definitions, CDR, RIHS01 hashes)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def msg_types():
    """The message classes by ROS 2 name (``typestore().types``)."""
    return typestore().types


def dds_type_name(typename: str) -> str:
    """``sensor_msgs/msg/Image`` -> ``sensor_msgs::msg::dds_::Image_`` (the name rmw_zenoh keys on)."""
    pkg, kind, name = _split_type(typename)
    return f"{pkg}::{kind}::dds_::{name}_"


def _split_type(typename: str) -> tuple[str, str, str]:
    parts = typename.split("/")
    if len(parts) != 3 or not all(parts):
        raise WireError(f"{typename!r} is not a ROS 2 type name (package/msg/Name)")
    return parts[0], parts[1], parts[2]


@lru_cache(maxsize=64)
def prepare(typename: str) -> None:
    """Have rosbags generate the type's CDR code now (~25 ms a type), not at its first sample."""
    typestore().get_msgdef(typename)


@lru_cache(maxsize=64)
def type_hash(typename: str) -> str:
    """The type's REP 2011 hash, ``RIHS01_<sha256 hex>``."""
    return typestore().hash_rihs01(typename)


def encode(msg, typename: str) -> bytes:
    """``msg`` (a ``rosbags`` message of ``typename``) as CDR with its encapsulation header."""
    return bytes(typestore().serialize_cdr(msg, typename))


def decode(raw, typename: str):
    """The message of ``typename`` in the CDR bytes ``raw``; :class:`WireError` if it is not one."""
    try:
        return typestore().deserialize_cdr(raw if isinstance(raw, (bytes, memoryview)) else bytes(raw), typename)
    except Exception as exc:  # rosbags raises plain errors of several kinds for a bad buffer
        raise WireError(f"not a {typename} in CDR ({len(raw)} bytes): {type(exc).__name__}: {exc}") from None


# -- key expressions --------------------------------------------------------------------------------
def topic_name(topic: str) -> str:
    """A topic's fully qualified name without the leading slash (``/a/b`` -> ``a/b``), checked."""
    name = topic.strip("/")
    if not name or "//" in name or any(c in name for c in "*$?#") or any(c.isspace() for c in name):
        raise WireError(f"{topic!r} is not a ROS 2 topic name")
    return name


def topic_key(domain_id: int, topic: str, typename: str) -> str:
    """The key expression a topic's samples are put on (see the module docstring)."""
    prepare(typename)
    return f"{int(domain_id)}/{topic_name(topic)}/{dds_type_name(typename)}/{type_hash(typename)}"


def mangle(name: str) -> str:
    """A name inside a liveliness key: ``/`` written ``%``; an empty name is ``%``."""
    return name.replace("/", "%") if name else "%"


def demangle(chunk: str) -> str:
    return "" if chunk == "%" else chunk.replace("%", "/")


#: QoS of a liveliness token, ``<rel>:<dur>:<hist>,<depth>:<deadline>:<lifespan>:<liveliness>``, each
#: field empty where it is rmw_zenoh's default (reliable, volatile, keep last 42, infinite durations,
#: automatic liveliness); reliability ``2`` is best effort, durability ``1`` transient local.
QOS_RELIABLE = "::,10:,:,:,,"
QOS_SENSOR = "2::,5:,:,:,,"  # best effort, keep last 5: what sensor_msgs publishers use
QOS_LATCHED = ":1:,1:,:,:,,"  # transient local, keep last 1: /tf_static


def is_transient_local(qos: str) -> bool:
    """Whether a QoS string (as above) asks for transient-local durability (late joiners get the
    last samples: Zenoh's advanced publisher's cache, as rmw_zenoh implements it)."""
    fields = qos.split(":")
    return len(fields) > 1 and fields[1] == "1"


def qos_depth(qos: str, default: int = 42) -> int:
    """The history depth of a QoS string (rmw_zenoh's default, 42, where the field is empty)."""
    try:
        depth = qos.split(":")[2].split(",")[1]
    except IndexError:
        return default
    return int(depth) if depth.isdigit() and int(depth) > 0 else default


@dataclass(frozen=True)
class Entity:
    """A node, publisher or subscription as its liveliness token names it."""

    domain_id: int
    zid: str  # the Zenoh session id, hex
    node_id: int
    entity_id: int
    kind: str  # NN, MP, MS
    namespace: str
    node_name: str
    enclave: str = ""
    topic: str | None = None
    typename: str | None = None
    type_hash: str | None = None
    qos: str | None = None

    @property
    def is_node(self) -> bool:
        return self.kind == "NN"


def liveliness_key(e: Entity) -> str:
    """The liveliness token of ``e`` (see the module docstring)."""
    if e.kind not in ("NN", "MP", "MS", "SS", "SC"):
        raise WireError(f"liveliness entity kind {e.kind!r}")
    parts = ["@ros2_lv", str(int(e.domain_id)), e.zid, str(int(e.node_id)), str(int(e.entity_id)), e.kind,
             mangle(e.enclave), mangle(e.namespace), e.node_name]
    if e.kind != "NN":
        if e.topic is None or e.typename is None:
            raise WireError("a publisher's or subscription's token needs its topic and type")
        parts += [mangle("/" + topic_name(e.topic)), dds_type_name(e.typename), e.type_hash or type_hash(e.typename),
                  e.qos or QOS_RELIABLE]
    return "/".join(parts)


def parse_liveliness_key(key: str) -> Entity:
    """The entity a liveliness token names; :class:`WireError` if it is not an rmw_zenoh token."""
    parts = str(key).split("/")
    if len(parts) < 9 or parts[0] != "@ros2_lv":
        raise WireError(f"{key!r} is not an rmw_zenoh liveliness token")
    try:
        domain, node_id, entity_id = int(parts[1]), int(parts[3]), int(parts[4])
    except ValueError:
        raise WireError(f"{key!r}: domain, node and entity ids must be integers") from None
    kind = parts[5]
    if kind == "NN":
        if len(parts) != 9:
            raise WireError(f"{key!r}: a node's token has 9 chunks, this one {len(parts)}")
        return Entity(domain, parts[2], node_id, entity_id, kind, demangle(parts[7]), parts[8], demangle(parts[6]))
    if len(parts) != 13:
        raise WireError(f"{key!r}: an endpoint's token has 13 chunks, this one {len(parts)}")
    dds = parts[10]
    try:
        pkg, kind_, rest = dds.split("::", 2)
        name = rest.split("::", 1)[1].rstrip("_") if rest.startswith("dds_::") else rest
    except ValueError:
        raise WireError(f"{key!r}: type {dds!r} is not a DDS type name") from None
    return Entity(domain, parts[2], node_id, entity_id, kind, demangle(parts[7]), parts[8], demangle(parts[6]),
                  demangle(parts[9]), f"{pkg}/{kind_}/{name}", parts[11], parts[12])


# -- the attachment ------------------------------------------------------------------------------------
GID_SIZE = 16  # bytes (RMW_GID_STORAGE_SIZE of Jazzy)


def gid_of(token: str) -> bytes:
    """An endpoint's GID as rmw_zenoh derives it: the XXH3-128 hash of its liveliness token,
    stored little-endian."""
    import xxhash

    return xxhash.xxh3_128(token.encode()).digest()[::-1]


@dataclass(frozen=True)
class Attachment:
    """What every sample carries beside its payload: the publisher's sequence number (1, 2, ...),
    its source timestamp (ns since the epoch) and the publisher's GID (16 bytes)."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        """zenoh-ext serialisation: two little-endian int64, then the GID as a sequence (its length
        as a LEB128 varint, then the bytes)."""
        if len(self.gid) != GID_SIZE:
            raise WireError(f"a GID is {GID_SIZE} bytes, not {len(self.gid)}")
        return struct.pack("<qq", self.sequence_number, self.source_timestamp_ns) + bytes([GID_SIZE]) + bytes(self.gid)

    @classmethod
    def decode(cls, raw) -> Attachment:
        raw = bytes(raw)
        if len(raw) != 17 + GID_SIZE or raw[16] != GID_SIZE:
            raise WireError(f"an rmw_zenoh attachment is {17 + GID_SIZE} bytes (int64, int64, GID), not {len(raw)}")
        seq, ts = struct.unpack_from("<qq", raw)
        return cls(seq, ts, raw[17:])

    @property
    def source_time(self) -> float:
        """The source timestamp in seconds since the epoch."""
        return self.source_timestamp_ns * 1e-9


# -- message builders and readers (ROS 2 field names) ----------------------------------------------------
def stamp(seconds: float | None = None):
    """A ``builtin_interfaces/msg/Time`` of ``seconds`` since the epoch (now when None)."""
    t = time.time() if seconds is None else float(seconds)
    sec = int(np.floor(t))
    return msg_types()["builtin_interfaces/msg/Time"](sec=sec, nanosec=min(999_999_999, int(round((t - sec) * 1e9))))


def stamp_seconds(t) -> float:
    return float(t.sec) + float(t.nanosec) * 1e-9


def header(seconds: float | None, frame_id: str):
    return msg_types()["std_msgs/msg/Header"](stamp=stamp(seconds), frame_id=frame_id)


def image(array: np.ndarray, encoding: str, seconds: float | None, frame_id: str):
    """A ``sensor_msgs/msg/Image`` of ``array`` (rgb8: (H, W, 3) uint8; 16UC1: (H, W) uint16 mm;
    32FC1: (H, W) float32 m), little-endian, rows packed."""
    a = np.ascontiguousarray(array)
    h, w = a.shape[:2]
    data = a.view(np.uint8).reshape(-1)
    return msg_types()["sensor_msgs/msg/Image"](header=header(seconds, frame_id), height=int(h), width=int(w),
                                                 encoding=encoding, is_bigendian=0, step=int(data.size // h), data=data)


def depth_mm(depth_m: np.ndarray) -> np.ndarray:
    """Float metres (0/NaN: no reading) -> uint16 millimetres, as realsense2_camera publishes."""
    mm = np.asarray(depth_m, dtype=np.float32) * np.float32(1000.0)  # one temporary, worked in place
    mm[~np.isfinite(mm)] = 0.0
    np.rint(mm, out=mm)
    np.clip(mm, 0.0, 65535.0, out=mm)
    return mm.astype("<u2")


def camera_info(intr, distortion, seconds: float | None, frame_id: str):
    """A ``sensor_msgs/msg/CameraInfo`` of the pinhole ``intr`` and OpenCV-order ``distortion``."""
    t = msg_types()
    d = [float(v) for v in (distortion or ())][:8]
    n = 8 if len(d) > 5 else 5
    K = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
    P = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return t["sensor_msgs/msg/CameraInfo"](
        header=header(seconds, frame_id), height=int(intr.height), width=int(intr.width),
        distortion_model="rational_polynomial" if n == 8 else "plumb_bob", d=np.array(d + [0.0] * (n - len(d))),
        k=np.array(K, dtype=float), r=np.eye(3).reshape(-1), p=np.array(P, dtype=float), binning_x=0, binning_y=0,
        roi=t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def tf_message(T: np.ndarray, parent: str, child: str, seconds: float | None = None):
    """A ``tf2_msgs/msg/TFMessage`` of one transform: ``T`` maps ``child`` points into ``parent``."""
    from ..ros.convert import matrix_to_transform

    t = msg_types()
    (x, y, z), (qx, qy, qz, qw) = matrix_to_transform(np.asarray(T, dtype=float))
    tr = t["geometry_msgs/msg/Transform"](translation=t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                                          rotation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
    ts = t["geometry_msgs/msg/TransformStamped"](header=header(seconds, parent), child_frame_id=child, transform=tr)
    return t["tf2_msgs/msg/TFMessage"](transforms=[ts])


def tf_matrix(msg, parent: str, child: str) -> np.ndarray | None:
    """The 4×4 of ``parent`` <- ``child`` in a ``TFMessage``, or None if it has none."""
    from ..ros.convert import transform_matrix

    for ts in msg.transforms:
        if ts.header.frame_id.lstrip("/") == parent and ts.child_frame_id.lstrip("/") == child:
            r, q = ts.transform.translation, ts.transform.rotation
            return transform_matrix((r.x, r.y, r.z), (q.x, q.y, q.z, q.w))
    return None


def string(text: str):
    """A ``std_msgs/msg/String`` (the JSON messages: events, skeletons, scenes, plans)."""
    return msg_types()["std_msgs/msg/String"](data=str(text))


def joint_state(names, positions, velocities=(), seconds: float | None = None):
    """A ``sensor_msgs/msg/JointState`` (rad, rad/s)."""
    return msg_types()["sensor_msgs/msg/JointState"](
        header=header(seconds, ""), name=list(names), position=np.asarray(positions, dtype=float),
        velocity=np.asarray(velocities, dtype=float), effort=np.zeros(0))


def marker(ns: str, mid: int, kind: int, rgba, position=(0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0), points=(),
           text: str = "", frame_id: str = "base_link", action: int = 0, seconds: float | None = None):
    """A ``visualization_msgs/msg/Marker`` (``kind``: the Marker constants, 1 cube, 4 line strip,
    9 text; ``action`` 0 add, 3 delete all), metres in ``frame_id``, no rotation, no lifetime."""
    t = msg_types()
    point = t["geometry_msgs/msg/Point"]
    x, y, z = (float(v) for v in position)
    return t["visualization_msgs/msg/Marker"](
        header=header(seconds, frame_id), ns=ns, id=int(mid), type=int(kind), action=int(action),
        pose=t["geometry_msgs/msg/Pose"](position=point(x=x, y=y, z=z),
                                         orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
        scale=t["geometry_msgs/msg/Vector3"](x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
        color=t["std_msgs/msg/ColorRGBA"](r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3])),
        lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
        points=[point(x=float(a), y=float(b), z=float(c)) for a, b, c in points], colors=[], texture_resource="",
        texture=t["sensor_msgs/msg/CompressedImage"](header=header(0.0, ""), format="", data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text=str(text), mesh_resource="",
        mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False)


def marker_array(markers):
    return msg_types()["visualization_msgs/msg/MarkerArray"](markers=list(markers))
