"""What the paper showed in RViz, published from the loop's events (an observer like the view).

=========================================  ===========================================================
``/nvp_hri/markers``                       ``visualization_msgs/MarkerArray`` in ``base_link``: Γ as
                                           boxes (green: graspable, grey: obstacle) with their index
                                           labels (namespace ``gamma``, ``labels``); the pointing ray
                                           (``ray``, an arrow); the highlighted target (``highlight``,
                                           yellow) and the locked ones (``locked``, blue); the planned
                                           TCP path (``path``, cyan line), the swept boxes (``swept``)
                                           and any collision points (``collisions``, red spheres)
``/nvp_hri/view`` (``sensor_msgs/Image``)  the annotated picture (rgb8) of each scene, target and plan,
                                           drawn on a worker thread (it takes ~0.2 s)
``/nvp_hri/events`` (``std_msgs/String``)  every event as JSON ``{"kind", "t", "data"}``; a scene event
                                           also carries ``data.scene`` (Scene.to_dict())
``/tf_static``                             ``base_link`` → ``nvp_hri_camera``: where nvp-hri believes
                                           the camera is (beside the driver's frame, a calibration
                                           check at a glance)
=========================================  ===========================================================

Colours follow the operator view's. ``examples/nvp-hri.rviz`` shows all of it.
"""

from __future__ import annotations

import json
import threading

import numpy as np

GRASPABLE = (0.20, 0.80, 0.25, 0.45)
OBSTACLE = (0.55, 0.55, 0.55, 0.45)
HIGHLIGHT = (1.0, 0.85, 0.0, 0.9)
LOCKED = (0.15, 0.45, 1.0, 0.9)
RAY = (1.0, 0.5, 0.0, 1.0)
PATH = (0.0, 0.85, 0.95, 1.0)
SWEPT = (0.0, 0.85, 0.95, 0.12)
COLLISION = (1.0, 0.1, 0.1, 1.0)


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


class RosFeedback:
    """An event observer publishing markers, the annotated picture, events and the camera's TF.
    ``base_frame``: the frame the markers are in (the robot's base)."""

    def __init__(self, base_frame: str = "base_link", prefix: str = "/nvp_hri", camera_frame: str = "nvp_hri_camera",
                 pictures: bool = True):
        from ..ros.runtime import init_node

        rospy = init_node("nvp_hri")
        from sensor_msgs.msg import Image
        from std_msgs.msg import String
        from visualization_msgs.msg import MarkerArray

        self._rospy = rospy
        self.base_frame, self.camera_frame = base_frame, camera_frame
        self.markers = rospy.Publisher(f"{prefix}/markers", MarkerArray, queue_size=10)
        self.events = rospy.Publisher(f"{prefix}/events", String, queue_size=200)
        self.view = rospy.Publisher(f"{prefix}/view", Image, queue_size=2)
        self._scene = None
        self._frame = None
        self._intent_targets: list[int] = []
        self._highlight: int | None = None
        self._tf = None
        self._tf_sent = None
        self._ids: dict[str, set[int]] = {}  # marker ids published per namespace
        self.published = 0
        self._pictures = pictures
        self._picture_job = None
        self._picture_cond = threading.Condition()
        self._closed = False
        if pictures:
            threading.Thread(target=self._draw_worker, name="ros-view", daemon=True).start()

    # -- the observer -----------------------------------------------------------------------------
    def __call__(self, event) -> None:
        from std_msgs.msg import String

        data = dict(event.data)
        if event.kind == "scene" and "scene" in event.objects:
            self._scene = event.objects["scene"]
            self._frame = event.objects.get("frame")
            self._intent_targets, self._highlight = [], None
            data["scene"] = self._scene.to_dict()
            self._send_tf(self._frame)
            self.markers.publish(self.scene_markers(self._scene))
            self._picture()
        elif event.kind == "frame":
            ray = event.objects.get("ray")
            self._highlight = data.get("target")
            self.markers.publish(self.frame_markers(ray, self._highlight))
        elif event.kind == "target":
            self._picture()
        elif event.kind == "intent":  # the command is finished: no ray, no highlight; the locked targets stay
            self._highlight = None
            self.markers.publish(self.frame_markers(None, None))
        elif event.kind == "approval" and data.get("target") is not None:
            self._intent_targets.append(int(data["target"]))
            self.markers.publish(self.frame_markers(None, self._highlight))
        elif event.kind == "plan" and "verdict" in event.objects:
            self.markers.publish(self.plan_markers(event.objects["verdict"]))
            self._picture(event.objects["verdict"])
        elif event.kind == "plan":
            self.markers.publish(self.plan_markers(None, data))
        self.events.publish(String(json.dumps({"kind": event.kind, "t": event.t, "data": data}, default=_json_default)))
        self.published += 1

    def close(self) -> None:
        with self._picture_cond:
            self._closed = True
            self._picture_cond.notify_all()

    # -- markers ----------------------------------------------------------------------------------
    def _marker(self, ns: str, mid: int, kind: int, colour, action: int = 0):
        from visualization_msgs.msg import Marker

        m = Marker()
        m.header.frame_id = self.base_frame
        m.header.stamp = self._rospy.Time.now()
        m.ns, m.id, m.type, m.action = ns, mid, kind, action
        m.pose.orientation.w = 1.0
        m.color.r, m.color.g, m.color.b, m.color.a = colour
        return m

    def _replace(self, arr, ns: str, markers: list) -> None:
        """``markers`` become namespace ``ns``'s: added to ``arr``, with a DELETE for every id of ``ns``
        published before and not among them. (RViz 1's DELETEALL clears every namespace, so it is
        never sent.)"""
        from visualization_msgs.msg import Marker

        ids = {m.id for m in markers}
        for old in sorted(self._ids.get(ns, set()) - ids):
            arr.markers.append(self._marker(ns, old, Marker.CUBE, (0, 0, 0, 0), action=Marker.DELETE))
        arr.markers.extend(markers)
        self._ids[ns] = ids

    def _box(self, ns: str, mid: int, lo, hi, colour):
        from visualization_msgs.msg import Marker

        m = self._marker(ns, mid, Marker.CUBE, colour)
        c, s = (np.asarray(lo) + np.asarray(hi)) / 2, np.maximum(np.asarray(hi) - np.asarray(lo), 1e-3)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in c)
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in s)
        return m

    def scene_markers(self, scene):
        """Γ: one box per object (graspable green, obstacle grey) and its index above it."""
        from visualization_msgs.msg import Marker, MarkerArray

        arr = MarkerArray()
        boxes, labels = [], []
        for o in scene.objects:
            boxes.append(self._box("gamma", o.index, o.box_min, o.box_max, GRASPABLE if o.graspable else OBSTACLE))
            t = self._marker("labels", o.index, Marker.TEXT_VIEW_FACING, (1, 1, 1, 1))
            t.pose.position.x, t.pose.position.y = float(o.box_center[0]), float(o.box_center[1])
            t.pose.position.z = float(o.box_max[2]) + 0.04
            t.scale.z, t.text = 0.04, str(o.index)
            labels.append(t)
        self._replace(arr, "gamma", boxes)
        self._replace(arr, "labels", labels)
        for ns in ("path", "swept", "collisions", "highlight", "locked"):  # a new scene: no plan, no targets yet
            self._replace(arr, ns, [])
        return arr

    def frame_markers(self, ray, highlight):
        """The pointing ray (an arrow, 1 m) and the highlighted and locked targets."""
        from geometry_msgs.msg import Point
        from visualization_msgs.msg import Marker, MarkerArray

        arr = MarkerArray()
        rays = []
        if ray is not None:
            m = self._marker("ray", 0, Marker.ARROW, RAY)
            a, b = np.asarray(ray.origin, float), np.asarray(ray.origin, float) + np.asarray(ray.direction, float)
            m.points = [Point(*map(float, a)), Point(*map(float, b))]
            m.scale.x, m.scale.y, m.scale.z = 0.01, 0.02, 0.04
            rays.append(m)
        self._replace(arr, "ray", rays)
        scene = self._scene
        shown = []
        if scene is not None and highlight is not None and highlight in scene:
            o = scene.get(highlight)
            shown.append(self._box("highlight", 0, o.box_min - 0.01, o.box_max + 0.01, HIGHLIGHT))
        self._replace(arr, "highlight", shown)
        locked = []
        for k, idx in enumerate(self._intent_targets):
            if scene is not None and idx in scene:
                o = scene.get(idx)
                locked.append(self._box("locked", k, o.box_min - 0.015, o.box_max + 0.015, LOCKED))
        self._replace(arr, "locked", locked)
        return arr

    def plan_markers(self, verdict, data=None):
        """The TCP path of the plan that will run, its swept boxes, and the collision points of the
        last refused attempt (from the plan event's attempts when no plan passed)."""
        from geometry_msgs.msg import Point
        from visualization_msgs.msg import Marker, MarkerArray

        arr = MarkerArray()
        path, swept, hit_markers = [], [], []
        points = []
        if verdict is not None:
            for motion in verdict.motions:
                if hasattr(motion, "samples"):
                    _, pos, _ = motion.samples(0.02, 10.0)
                    points += [Point(*map(float, p)) for p in pos]
            if points:
                m = self._marker("path", 0, Marker.LINE_STRIP, PATH)
                m.points, m.scale.x = points, 0.006
                path.append(m)
            for k, seg in enumerate(verdict.segments):
                a, b = np.asarray(seg.start), np.asarray(seg.end)
                lo, hi = np.minimum(a, b) + np.asarray(seg.rel_min), np.maximum(a, b) + np.asarray(seg.rel_max)
                swept.append(self._box("swept", k, lo, hi, SWEPT))
            hits = [c.point for c in verdict.collisions]
        else:
            attempts = (data or {}).get("attempts") or []
            last = attempts[-1] if attempts else {}
            verdict_d = last.get("verdict") if isinstance(last, dict) else None
            hits = [c.get("point") for c in (verdict_d or {}).get("collisions", []) if isinstance(c, dict)]
        if hits:
            m = self._marker("collisions", 0, Marker.SPHERE_LIST, COLLISION)
            m.points = [Point(*map(float, p)) for p in hits if p is not None and len(p) == 3]
            m.scale.x = m.scale.y = m.scale.z = 0.03
            hit_markers.append(m)
        self._replace(arr, "path", path)
        self._replace(arr, "swept", swept)
        self._replace(arr, "collisions", hit_markers)
        return arr

    # -- TF and the picture -----------------------------------------------------------------------
    def _send_tf(self, frame) -> None:
        if frame is None:
            return
        T = np.asarray(frame.T_base_cam, dtype=float)
        if self._tf_sent is not None and np.allclose(self._tf_sent, T):
            return
        import tf2_ros
        from geometry_msgs.msg import TransformStamped

        from ..ros.convert import matrix_to_transform

        if self._tf is None:
            self._tf = tf2_ros.StaticTransformBroadcaster()
        (x, y, z), (qx, qy, qz, qw) = matrix_to_transform(T)
        tf = TransformStamped()
        tf.header.stamp = self._rospy.Time.now()
        tf.header.frame_id, tf.child_frame_id = self.base_frame, self.camera_frame
        tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z = x, y, z
        tf.transform.rotation.x, tf.transform.rotation.y, tf.transform.rotation.z, tf.transform.rotation.w = qx, qy, qz, qw
        self._tf.sendTransform(tf)
        self._tf_sent = T

    def _picture(self, verdict=None) -> None:
        if not self._pictures or self._frame is None or self._scene is None:
            return
        with self._picture_cond:
            self._picture_job = (self._frame, self._scene, self._highlight, verdict)
            self._picture_cond.notify_all()

    def _draw_worker(self) -> None:
        from ..ros.convert import rgb_message
        from .draw import draw_interaction

        while True:
            with self._picture_cond:
                while self._picture_job is None and not self._closed:
                    self._picture_cond.wait()
                if self._closed:
                    return
                job, self._picture_job = self._picture_job, None
            frame, scene, highlight, verdict = job
            try:
                img = np.asarray(draw_interaction(frame, scene, verdict=verdict, highlight=highlight))
                self.view.publish(rgb_message(img, self._rospy.Time.now(), self.camera_frame))
            except Exception as exc:  # a picture must never stop the loop
                import sys

                print(f"nvp-hri: the ROS view picture failed: {type(exc).__name__}: {exc}", file=sys.stderr)
