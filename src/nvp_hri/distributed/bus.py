"""A node's Zenoh session: publishers and subscriptions in the ``rmw_zenoh`` format
(:mod:`~nvp_hri.distributed.wire`), liveliness, and the checks every received sample passes.

**Topology** (as ``rmw_zenoh``'s default): every node is a Zenoh *peer* that listens on
``tcp/127.0.0.1:0`` (a free port, this host only) and connects to the *router* at
``tcp/127.0.0.1:7447`` (``nvp-hri node router``, or a ROS 2 graph's ``rmw_zenohd``); through it
peers learn of each other and then talk directly. Multicast scouting is off: nothing is found
or offered beyond the endpoints the cell file's ``[distributed]`` table names.

**What a subscription drops**: a sample without a valid attachment, one whose CDR does not decode
as the topic's type, and one whose sequence number is not newer than the last accepted from the
same publisher (a duplicate or out-of-order sample); each is counted (:class:`Subscription`). Age
limits are the reader's to apply: every accepted sample comes with its source time.
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ..errors import ConfigError
from . import wire

ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass(frozen=True)
class DistributedConfig:
    """The cell file's ``[distributed]`` table.

    ``router``: endpoints every node connects to; ``listen``: where each node listens (127.0.0.1
    only unless named otherwise); ``domain_id``: the ROS 2 domain; ``shared_memory``: Zenoh's
    shared memory between the processes of one host for large samples; ``frame_max_age_s``: a
    camera frame older than this is refused (s); ``scene_max_age_s`` / ``target_max_age_s``: no plan
    executes on a scene or a locked target older than this; ``node_timeout_s``: how long the
    planner waits for the other nodes to be up and for the robot node's first answer;
    ``perception_timeout_s``: how long a segmentation request may take (SAM on a CPU takes
    minutes); ``tls``: Zenoh's TLS settings (``root_ca_certificate``,
    ``listen_certificate``, ``listen_private_key``, ...) for endpoints named ``tls/host:port``."""

    domain_id: int = 0
    router: tuple[str, ...] = (ROUTER_ENDPOINT,)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    shared_memory: bool = False
    frame_max_age_s: float = 0.5
    scene_max_age_s: float = 120.0
    target_max_age_s: float = 30.0
    node_timeout_s: float = 30.0
    perception_timeout_s: float = 300.0
    tls: dict = field(default_factory=dict)
    #: Zenoh's ``access_control`` settings for this node's own session (rules, subjects by their
    #: certificates' common names, policies): with mutual TLS, who may put what on this node.
    access_control: dict = field(default_factory=dict)
    #: The stages that run as nodes of their own (the planner node runs the others itself):
    #: camera, posture and robot always; perception and speech when named.
    nodes: tuple[str, ...] = ("camera", "posture", "robot")

    @classmethod
    def from_table(cls, table: dict | None, source: str = "[distributed]") -> DistributedConfig:
        if table is not None and not isinstance(table, dict):
            raise ConfigError(f"{source}: expected a table, got {type(table).__name__}")
        t = dict(table or {})
        known = {"domain_id", "router", "listen", "shared_memory", "frame_max_age_s", "scene_max_age_s",
                 "target_max_age_s", "node_timeout_s", "perception_timeout_s", "tls", "nodes", "access_control"}
        unknown = sorted(set(t) - known)
        if unknown:
            raise ConfigError(f"{source}: unknown setting(s) {unknown}; known: {', '.join(sorted(known))}")
        out = {}
        if "domain_id" in t:
            d = t["domain_id"]
            if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= 232:
                raise ConfigError(f"{source}.domain_id: expected an integer 0..232 (ROS 2 domains), got {d!r}")
            out["domain_id"] = d
        for key in ("router", "listen"):
            if key in t:
                v = t[key]
                v = [v] if isinstance(v, str) else v
                if not isinstance(v, list) or not all(isinstance(e, str) and "/" in e for e in v):
                    raise ConfigError(f"{source}.{key}: expected Zenoh endpoints like \"tcp/127.0.0.1:7447\", got {t[key]!r}")
                out[key] = tuple(v)
        if "shared_memory" in t:
            if not isinstance(t["shared_memory"], bool):
                raise ConfigError(f"{source}.shared_memory: expected true or false")
            out["shared_memory"] = t["shared_memory"]
        for key in ("frame_max_age_s", "scene_max_age_s", "target_max_age_s", "node_timeout_s", "perception_timeout_s"):
            if key in t:
                v = t[key]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 3600:
                    raise ConfigError(f"{source}.{key}: expected seconds in (0, 3600], got {v!r}")
                out[key] = float(v)
        if "nodes" in t:
            v = t["nodes"]
            allowed = ("camera", "posture", "perception", "speech", "robot")
            if not isinstance(v, list) or not all(n in allowed for n in v) or len(set(v)) != len(v):
                raise ConfigError(f"{source}.nodes: expected a list of {', '.join(allowed)} (each once), got {v!r}")
            missing = [n for n in ("camera", "posture", "robot") if n not in v]
            if missing:
                raise ConfigError(f"{source}.nodes: {', '.join(missing)} always run as nodes; add them")
            out["nodes"] = tuple(v)
        if "access_control" in t:
            if not isinstance(t["access_control"], dict):
                raise ConfigError(f"{source}.access_control: expected a table of Zenoh access-control settings")
            out["access_control"] = dict(t["access_control"])
        if "tls" in t:
            if not isinstance(t["tls"], dict) or not all(isinstance(v, (str, bool)) for v in t["tls"].values()):
                raise ConfigError(f"{source}.tls: expected a table of Zenoh TLS settings (file paths, true/false)")
            out["tls"] = dict(t["tls"])
        return cls(**out)

    def zenoh_config(self, mode: str = "peer", listen: tuple[str, ...] | None = None, connect=None):
        import zenoh

        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(mode))
        c.insert_json5("scouting/multicast/enabled", "false")
        # as rmw_zenoh's session config: samples carry a Zenoh timestamp (a transient-local
        # publisher's cache answers late subscribers in order)
        c.insert_json5("timestamping/enabled", json.dumps({"router": True, "peer": True, "client": True}))
        c.insert_json5("listen/endpoints", json.dumps(list(self.listen if listen is None else listen)))
        c.insert_json5("connect/endpoints", json.dumps(list(self.router if connect is None else connect)))
        if self.shared_memory:
            c.insert_json5("transport/shared_memory/enabled", "true")
        if self.tls:
            try:
                c.insert_json5("transport/link/tls", json.dumps(self.tls))
            except Exception as exc:  # zenoh.ZError: an unknown key, a value of the wrong type
                raise ConfigError(f"[distributed.tls]: {exc}") from None
        if self.access_control:
            try:
                c.insert_json5("access_control", json.dumps(self.access_control))
            except Exception as exc:
                raise ConfigError(f"[distributed.access_control]: {exc}") from None
        return c


def _open(config):
    try:
        import zenoh
    except ImportError:
        raise ConfigError("the distributed nodes need Zenoh: pip install 'nvp-hri[distributed]'") from None
    try:
        return zenoh.open(config)
    except Exception as exc:  # zenoh.ZError: a bad endpoint, a port in use
        raise ConfigError(f"Zenoh session: {exc}") from None


class Router:
    """A Zenoh router on ``endpoint`` (what ``rmw_zenohd`` is to a ROS 2 graph): the rendezvous
    through which the nodes find each other. ``nvp-hri node router``."""

    def __init__(self, endpoint: str = ROUTER_ENDPOINT, config: DistributedConfig | None = None):
        self.endpoint = endpoint
        self._session = _open((config or DistributedConfig()).zenoh_config("router", (endpoint,), ()))

    def close(self) -> None:
        self._session.close()


class Subscription:
    """Samples of one topic: the newest accepted one (``latest``), an optional callback for every
    one, and counts of what was dropped (``duplicates``: not newer than the last from its publisher;
    ``bad``: no valid attachment or CDR that does not decode; ``last_error``: why)."""

    def __init__(self, bus: Bus, topic: str, typename: str, callback: Callable | None, qos: str):
        self.topic, self.typename = topic, typename
        self.callback = callback
        self.received = self.duplicates = self.bad = 0
        self.last_error: str | None = None
        self._last_seq: dict[bytes, int] = {}
        self._latest = None  # (msg, attachment, received wall time)
        self._cond = threading.Condition()
        self.key = wire.topic_key(bus.config.domain_id, topic, typename)
        self._token = bus._token("MS", topic, typename, qos)
        if wire.is_transient_local(qos):  # a late joiner asks the publishers' caches (as rmw_zenoh does)
            import zenoh.ext as zext

            self._sub = zext.declare_advanced_subscriber(
                bus.session, self.key, self._on_sample,
                history=zext.HistoryConfig(detect_late_publishers=True, max_samples=wire.qos_depth(qos)))
        else:
            self._sub = bus.session.declare_subscriber(self.key, self._on_sample)

    def _on_sample(self, sample) -> None:
        received = time.time()
        try:
            if sample.attachment is None:
                raise wire.WireError("no attachment (rmw_zenoh puts a sequence number, timestamp and GID on each)")
            att = wire.Attachment.decode(sample.attachment.to_bytes())
            with self._cond:
                last = self._last_seq.get(att.gid)
                if last is not None and att.sequence_number <= last:
                    self.duplicates += 1
                    return
                self._last_seq[att.gid] = att.sequence_number
            msg = wire.decode(sample.payload.to_bytes(), self.typename)
        except wire.WireError as exc:
            with self._cond:
                self.bad += 1
                self.last_error = str(exc)
            return
        with self._cond:
            self.received += 1
            self._latest = (msg, att, received)
            self._cond.notify_all()
        if self.callback is not None:
            self.callback(msg, att, received)

    def latest(self):
        """(message, attachment, received wall time) of the newest accepted sample, or None."""
        with self._cond:
            return self._latest

    def wait(self, newer_than: int = 0, timeout: float = 1.0, gid: bytes | None = None):
        """The newest sample once its sequence number is above ``newer_than`` (from ``gid`` when
        given), or None after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                got = self._latest
                if got is not None and got[1].sequence_number > newer_than and (gid is None or got[1].gid == gid):
                    return got
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def close(self) -> None:
        self._sub.undeclare()
        self._token.undeclare()


class Publisher:
    """Puts messages of one type on one topic with the rmw_zenoh attachment (sequence numbers from 1)."""

    def __init__(self, bus: Bus, topic: str, typename: str, qos: str, express: bool = False):
        import zenoh

        self.bus, self.topic, self.typename = bus, topic, typename
        self.key = wire.topic_key(bus.config.domain_id, topic, typename)
        entity = bus._entity("MP", next(bus._ids), topic, typename, qos)
        token = wire.liveliness_key(entity)
        self.gid = wire.gid_of(token)
        self.sequence_number = 0
        self._lock = threading.Lock()
        self._token = bus.session.liveliness().declare_token(token)
        # Reliable topics block when the link is full rather than lose a sample; best-effort ones
        # (camera images) drop it, as a DDS best-effort writer would.
        congestion = zenoh.CongestionControl.DROP if qos.startswith("2:") else zenoh.CongestionControl.BLOCK
        if wire.is_transient_local(qos):  # the last samples stay with the publisher for late subscribers
            import zenoh.ext as zext

            self._pub = zext.declare_advanced_publisher(
                bus.session, self.key, express=express, congestion_control=congestion,
                cache=zext.CacheConfig(max_samples=wire.qos_depth(qos)), publisher_detection=True)
        else:
            self._pub = bus.session.declare_publisher(self.key, express=express, congestion_control=congestion)
        #: Seconds the last publish() took (serialisation and the put).
        self.last_publish_s = 0.0

    def publish(self, msg, source_time: float | None = None) -> int:
        """Serialise ``msg`` and put it; its sequence number."""
        t0 = time.perf_counter()
        raw = wire.encode(msg, self.typename)
        with self._lock:
            self.sequence_number += 1
            seq = self.sequence_number
            att = wire.Attachment(seq, time.time_ns() if source_time is None else int(source_time * 1e9), self.gid)
            self._pub.put(raw, attachment=att.encode())
        self.last_publish_s = time.perf_counter() - t0
        return seq

    def close(self) -> None:
        self._pub.undeclare()
        self._token.undeclare()


class Bus:
    """One node's Zenoh session (see the module docstring): ``publisher``, ``subscribe``, ``watch``
    for other nodes' liveliness; ``close`` withdraws its tokens (other nodes see it leave)."""

    def __init__(self, node_name: str, config: DistributedConfig | None = None, namespace: str = ""):
        self.config = config or DistributedConfig()
        self.node_name, self.namespace = node_name, namespace
        self.session = _open(self.config.zenoh_config())
        self.zid = str(self.session.zid())
        self._ids = itertools.count(1)
        self._closables: list = []
        self._node_token = self.session.liveliness().declare_token(wire.liveliness_key(self._entity("NN", 0)))

    def _entity(self, kind: str, entity_id: int, topic=None, typename=None, qos=None) -> wire.Entity:
        return wire.Entity(self.config.domain_id, self.zid, 0, entity_id, kind, self.namespace, self.node_name,
                           topic=topic, typename=typename, qos=qos)

    def _token(self, kind, topic, typename, qos, entity_id=None):
        e = self._entity(kind, next(self._ids) if entity_id is None else entity_id, topic, typename, qos)
        return self.session.liveliness().declare_token(wire.liveliness_key(e))

    def publisher(self, topic: str, typename: str, qos: str = wire.QOS_RELIABLE, express: bool = False) -> Publisher:
        p = Publisher(self, topic, typename, qos, express)
        self._closables.append(p)
        return p

    def subscribe(self, topic: str, typename: str, callback: Callable | None = None,
                  qos: str = wire.QOS_RELIABLE) -> Subscription:
        s = Subscription(self, topic, typename, callback, qos)
        self._closables.append(s)
        return s

    def watch(self, callback: Callable[[wire.Entity, bool], None]):
        """Call ``callback(entity, alive)`` for every node token on this domain, those present now
        included; a node that dies or closes is reported with ``alive`` False."""

        def on(sample):
            try:
                e = wire.parse_liveliness_key(str(sample.key_expr))
            except wire.WireError:
                return
            if e.is_node:
                callback(e, str(sample.kind).endswith("PUT"))

        sub = self.session.liveliness().declare_subscriber(f"@ros2_lv/{self.config.domain_id}/**", on, history=True)
        self._closables.append(sub)
        return sub

    def close(self) -> None:
        for c in reversed(self._closables):
            try:
                (c.close if hasattr(c, "close") else c.undeclare)()
            except Exception:  # a session already gone
                pass
        self._closables.clear()
        try:
            self._node_token.undeclare()
        finally:
            self.session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class NodeWatch:
    """Which nodes (by name) are alive now, from their liveliness tokens; ``lost(name)`` says why
    a node that was seen is gone."""

    def __init__(self, bus: Bus, on_change: Callable[[str, bool], None] | None = None):
        self._alive: dict[str, set[str]] = {}
        self._seen: set[str] = set()
        self._lock = threading.Lock()
        self.on_change = on_change
        bus.watch(self._on)

    def _on(self, entity: wire.Entity, alive: bool) -> None:
        with self._lock:
            zids = self._alive.setdefault(entity.node_name, set())
            before = bool(zids)
            (zids.add if alive else zids.discard)(entity.zid)
            now = bool(zids)
            if alive:
                self._seen.add(entity.node_name)
        if self.on_change is not None and before != now:
            self.on_change(entity.node_name, now)

    def alive(self, name: str) -> bool:
        with self._lock:
            return bool(self._alive.get(name))

    def seen(self, name: str) -> bool:
        with self._lock:
            return name in self._seen

    def wait_for(self, names, timeout: float) -> list[str]:
        """Wait until every node in ``names`` is alive; the ones still missing after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            missing = [n for n in names if not self.alive(n)]
            if not missing or time.monotonic() > deadline:
                return missing
            time.sleep(0.02)
