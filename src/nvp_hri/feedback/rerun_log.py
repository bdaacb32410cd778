"""3D log of an interaction with Rerun (``pip install 'nvp-hri[rerun]'``).

An event observer (see :mod:`nvp_hri.app.events`) that logs, per frame on the ``session`` timeline
(seconds on the session clock) and the ``run`` sequence:

=========================  =======================================================================
``world/points``           the camera's point cloud in the base frame (every ``stride``-th pixel)
``world/clusters``         Γ boxes with their indices (green graspable, orange obstacle)
``world/clusters/points``  each cluster's points, coloured by cluster
``world/skeleton``         the operator's joints and bones (base frame)
``world/ray``              the pointing ray (elbow → wrist, extended 1.2 m)
``world/target``           the highlighted target's box
``world/plan/path``        the planned TCP path of the plan that will run
``world/plan/swept``       the swept box of the gripper (+ carried object) along each segment
``world/plan/collisions``  where rejected attempts hit an obstacle (TCP at first contact)
``camera/image``           the colour image
``log``                    what was heard, approvals, verdicts, execution results
=========================  =======================================================================

Base frame: x forward, y left, z up, metres (logged as right-handed Z-up).
"""

from __future__ import annotations

import numpy as np

from ..errors import DependencyMissing

GRASPABLE = (40, 220, 90)
OBSTACLE = (255, 150, 30)
BONES = [("left_shoulder", "right_shoulder"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"),
         ("right_wrist", "right_index"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
         ("left_wrist", "left_index"), ("nose", "right_eye"), ("nose", "left_eye")]


def _rerun():
    try:
        import rerun as rr
    except ImportError:
        raise DependencyMissing("the 3D log needs rerun-sdk: pip install 'nvp-hri[rerun]'") from None
    return rr


class RerunLog:
    """Log events to a Rerun recording: ``save`` writes an .rrd file; ``spawn`` opens the viewer
    (shipped with rerun-sdk) and streams to it live. At least one of the two is needed."""

    def __init__(self, save: str | None = None, spawn: bool = False, stride: int = 4,
                 application_id: str = "nvp-hri"):
        from ..errors import ConfigError

        if not save and not spawn:
            raise ConfigError("RerunLog: pass save='FILE.rrd' and/or spawn=True")
        if stride < 1:
            raise ConfigError("RerunLog.stride: pixels between logged points, >= 1")
        rr = self.rr = _rerun()
        self.stride = stride
        self.rec = rr.RecordingStream(application_id)
        if spawn:
            self.rec.spawn()
        if save:
            self.rec.save(str(save))  # with spawn too: the file keeps everything from here on
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._run = 0
        self._scene = None

    def _time(self, t: float) -> None:
        self.rec.set_time("run", sequence=self._run)
        self.rec.set_time("session", duration=float(t))

    def __call__(self, event) -> None:
        rr, rec, k, d = self.rr, self.rec, event.kind, event.data
        if k == "run_start":
            self._run += 1
            self._time(event.t)
            rec.log("log", rr.TextLog(f"run {d.get('scenario')} seed {d.get('seed')}"))
            return
        self._time(event.t)
        if k == "scene" and "frame" in event.objects:
            self._log_scene(event.objects["frame"], event.objects["scene"])
        elif k == "frame":
            self._log_pointing(event.objects.get("skeleton"), d.get("target"))
        elif k == "utterance":
            rec.log("log", rr.TextLog(f"heard \u201c{d.get('text')}\u201d" + (f" → {d['prompt']}" if d.get("prompt") else "")))
        elif k == "approval":
            rec.log("log", rr.TextLog(f"approved {d.get('action')} #{d.get('target')}"))
        elif k == "plan":
            self._log_plan(event.objects.get("verdict"), d.get("attempts") or [], d.get("ok"))
        elif k == "execution":
            r = d.get("result") or {}
            rec.log("log", rr.TextLog(f"executed {r.get('steps_done')} steps: " + ("ok" if r.get("ok") else str(r.get("failure"))),
                                      level="INFO" if r.get("ok") else "WARN"))
        elif k == "stop":
            rec.log("log", rr.TextLog("STOP", level="WARN"))

    def _log_scene(self, frame, scene) -> None:
        from ..geometry import deproject, transform_points

        rr, rec = self.rr, self.rec
        self._scene = scene
        s = self.stride
        depth = frame.depth[::s, ::s]
        v, u = np.indices(depth.shape)
        px = np.column_stack([u.ravel() * s, v.ravel() * s])
        pts = deproject(frame.depth, frame.intrinsics, px)
        ok = np.all(np.isfinite(pts), axis=1)
        base = transform_points(frame.T_base_cam, pts[ok])
        colours = frame.rgb[px[ok, 1], px[ok, 0]]
        rec.log("world/points", rr.Points3D(base, colors=colours, radii=0.002))
        rec.log("camera/image", rr.Image(frame.rgb))
        objs = scene.objects
        rec.log("world/clusters", rr.Boxes3D(centers=[o.box_center for o in objs], half_sizes=[o.size / 2 for o in objs],
                                             labels=[f"#{o.index}" for o in objs],
                                             colors=[GRASPABLE if o.graspable else OBSTACLE for o in objs]))
        cl_pts, cl_ids = [], []
        for o in objs:
            if o.points is not None and len(o.points):
                p = np.asarray(o.points)[:: max(1, len(o.points) // 800)]
                cl_pts.append(p)
                cl_ids.append(np.full(len(p), o.index))
        if cl_pts:
            rec.log("world/clusters/points", rr.Points3D(np.vstack(cl_pts), class_ids=np.concatenate(cl_ids), radii=0.003))

    def _log_pointing(self, skeleton, target) -> None:
        rr, rec = self.rr, self.rec
        if skeleton is not None:
            j = skeleton.joints
            names = list(j)
            rec.log("world/skeleton", rr.Points3D([j[n] for n in names], labels=names, radii=0.012,
                                                  colors=(255, 40, 200)))
            rec.log("world/skeleton/bones", rr.LineStrips3D([[j[a], j[b]] for a, b in BONES if a in j and b in j],
                                                            colors=(255, 40, 200)))
            if skeleton.has("right_elbow", "right_wrist"):
                e, w = np.asarray(j["right_elbow"]), np.asarray(j["right_wrist"])
                dvec = (w - e) / np.linalg.norm(w - e)
                rec.log("world/ray", rr.Arrows3D(origins=[e], vectors=[dvec * (np.linalg.norm(w - e) + 1.2)],
                                                 colors=(255, 40, 200)))
        if target is not None and self._scene is not None and target in self._scene:
            o = self._scene.get(target)
            rec.log("world/target", rr.Boxes3D(centers=[o.box_center], half_sizes=[o.size / 2 + 0.01],
                                               labels=[f"target #{o.index}"], colors=(255, 255, 0), radii=0.004))
        else:
            rec.log("world/target", rr.Clear(recursive=False))

    def _log_plan(self, verdict, attempts, ok) -> None:
        rr, rec = self.rr, self.rec
        hits = [c["point"] for a in attempts for c in a.get("collisions", [])]
        if hits:
            rec.log("world/plan/collisions", rr.Points3D(hits, colors=(255, 0, 0), radii=0.012))
        rec.log("log", rr.TextLog(f"plan {'passed' if ok else 'refused'} after {len(attempts)} attempt(s)",
                                  level="INFO" if ok else "WARN"))
        if verdict is None or not verdict.segments:
            return
        segs = verdict.segments
        path = [segs[0].start] + [sg.end for sg in segs]
        rec.log("world/plan/path", rr.LineStrips3D([path], colors=(0, 230, 255), radii=0.003))
        lo = [np.minimum(sg.start, sg.end) + np.asarray(sg.rel_min) for sg in segs]
        hi = [np.maximum(sg.start, sg.end) + np.asarray(sg.rel_max) for sg in segs]
        rec.log("world/plan/swept", rr.Boxes3D(mins=lo, sizes=[h - m for m, h in zip(lo, hi)],
                                               labels=[f"step {sg.step}" for sg in segs], colors=(0, 230, 255, 60)))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
