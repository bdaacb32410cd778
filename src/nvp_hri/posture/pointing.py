"""Deictic posture → pointing ray → target, with filtering, a steady highlight and ambiguity.

Rays (``RAYS``; every one is a half-line starting at the hand, so objects behind it never count):

* ``forearm`` — elbow → wrist, the paper's (its users pointed with the right forearm);
* ``eye_index`` — dominant eye → index fingertip: people put the fingertip on their line of sight
  to the target (Taylor & McCloskey 1988; Henriques & Crawford 2002; Mayer et al. CHI 2015), so
  this line carries the aim, while the forearm is offset from it;
* ``shoulder_wrist`` — shoulder → wrist, a long baseline that is robust to joint noise.

``arm="auto"`` takes the extended arm (raised and nearly straight) instead of always the right.

``ray="mixture"`` (the default) assumes no aiming style: every frame gives all three rays, and an object's score
is a soft minimum of its angles from them, each ray weighted by how likely it is that this person
aims along it (:class:`AimProfile`: even at first; each confirmed target is evidence of which ray
the person aims with, so the weights sharpen over a session and can be saved with the operator's
profile). Two objects that different rays favour come out close, and close is asked about. The
profile also learns each ray's systematic angular offset for this person (people aim consistently
a few degrees off, each in their own way: Mayer et al. CHI 2018), and every ray is turned by it
before it is scored.

Target: I_t = the candidate nearest the ray among objects in front of the hand, by ``metric``
``"angle"`` (angle between the ray and the direction to the object centre from the ray's proximal
joint — the eye, elbow or shoulder —, degrees) or ``"line"``
(the paper's point-to-line distance d_k, metres); actions that pick only consider graspable objects.
When the best two are within ``ambiguity_margin`` (same unit as the metric) the estimate is
ambiguous: :meth:`TargetTracker.target_at` returns an :class:`AmbiguousTarget` with a question for
the user ("the left one or the right one?") instead of guessing.

:class:`TargetTracker` keeps the recent frames: the target locks at the approval word from the
frames around it, weighted by their distance in time to the word (a Gaussian); the per-frame
highlight changes only after a new object has won ``dwell_frames`` frames in a row (hysteresis).
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, NoPersonInView, NotPointing, PerceptionError
from ..geometry import point_line_distance
from ..scene import Scene
from .skeleton import Skeleton

PICKING_ACTIONS = frozenset({"pick", "give"})
#: ray kind → (proximal joint, distal joint), without the side ("right_"/"left_")
RAYS = {"forearm": ("elbow", "wrist"), "eye_index": ("eye", "index"), "shoulder_wrist": ("shoulder", "wrist")}
#: The rays ``ray="mixture"`` weighs, in the order that breaks ties in the display ray.
MIXTURE_RAYS = ("eye_index", "forearm", "shoulder_wrist")
RAY_CHOICES = (*RAYS, "mixture")
ARMS = ("right", "left", "auto")
METRICS = ("angle", "line")


@dataclass(frozen=True)
class PointingRay:
    """Half-line ``origin + s * direction`` (s ≥ 0), base frame, metres; ``direction`` is unit.

    ``p1``, ``p2``: the two joints it is drawn through (the paper's l1, l2); ``origin`` is the distal
    one (the hand). ``kind`` and ``arm`` say which ray of which arm it is.
    """

    origin: np.ndarray
    direction: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    kind: str = "forearm"
    arm: str = "right"


def arm_extension(skeleton: Skeleton, side: str) -> tuple[float, float]:
    """(straightness, elevation) of one arm; NaN if a joint is missing. Base frame (z up).

    straightness = |shoulder → wrist| / (|shoulder → elbow| + |elbow → wrist|) (1 = straight);
    elevation = (wrist z − shoulder z) / the arm's length (a hand resting on the table: about −0.55).
    """
    names = (f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist")
    if not skeleton.has(*names):
        return float("nan"), float("nan")
    s, e, w = (skeleton.joint(n) for n in names)
    length = np.linalg.norm(e - s) + np.linalg.norm(w - e)
    if length < 1e-6:
        return float("nan"), float("nan")
    return float(np.linalg.norm(w - s) / length), float((w - s)[2] / length)


def active_arm(skeleton: Skeleton, min_straightness: float = 0.68, min_elevation: float = -1.0) -> str:
    """The pointing arm: of the arms that are raised and straight enough, the straighter one.

    Raises NotPointing when neither visible arm is raised, NoPersonInView when no arm is visible.
    """
    ext = {side: arm_extension(skeleton, side) for side in ("right", "left")}
    seen = {s: v for s, v in ext.items() if np.isfinite(v[0])}
    if not seen:
        raise NoPersonInView("no arm in view: the skeleton lacks a shoulder, elbow or wrist on both sides "
                             "(is the pointing arm out of the frame?)")
    ok = {s: v for s, v in seen.items() if v[0] >= min_straightness and v[1] >= min_elevation}
    if not ok:
        desc = ", ".join(f"{s} arm {v[0]:.2f} straight, elevation {v[1]:.2f}" for s, v in seen.items())
        raise NotPointing(f"no arm is pointing ({desc}; need ≥ {min_straightness} and ≥ {min_elevation})"
                          + ("" if len(seen) == 2 else "; the other arm is not in view"))
    return max(ok, key=lambda s: ok[s][0])


def pointing_ray(skeleton: Skeleton, kind: str = "forearm", arm: str = "right", eye: str = "right") -> PointingRay:
    """The ``kind`` ray of ``arm`` ("right", "left" or "auto") of a base-frame skeleton.

    ``eye``: the sighting eye for ``eye_index`` ("right", "left", or "mid" for the midpoint); if it
    is not visible the other eye is used. Raises NoPersonInView when a joint is missing or NaN.
    """
    if skeleton.frame != "base":
        raise ValueError("pointing_ray: convert the skeleton to the base frame first (Skeleton.to_base)")
    if kind not in RAYS:
        raise ConfigError(f"unknown ray {kind!r}; known: {', '.join(RAYS)}")
    if arm not in ARMS:
        raise ConfigError(f"unknown arm {arm!r}; known: {', '.join(ARMS)}")
    side = active_arm(skeleton) if arm == "auto" else arm
    a, b = RAYS[kind]
    distal = f"{side}_{b}"
    if a == "eye":
        order = {"right": ("right_eye", "left_eye"), "left": ("left_eye", "right_eye"), "mid": ()}[eye]
        if eye == "mid" and skeleton.has("right_eye", "left_eye"):
            p1 = (skeleton.joint("right_eye") + skeleton.joint("left_eye")) / 2
        else:
            name = next((n for n in order or ("right_eye", "left_eye") if skeleton.has(n)), None)
            if name is None:
                raise NoPersonInView(f"no {kind} pointing ray: no eye is visible")
            p1 = skeleton.joint(name)
        proximal = "eye"
    else:
        proximal = f"{side}_{a}"
        if not skeleton.has(proximal):
            raise NoPersonInView(f"no {kind} pointing ray: the skeleton has no usable '{proximal}' "
                                 "(out of the frame, or no depth there?)")
        p1 = skeleton.joint(proximal)
    if not skeleton.has(distal):
        raise NoPersonInView(f"no {kind} pointing ray: the skeleton has no usable '{distal}' "
                             "(out of the frame, or no depth there?)")
    p2 = skeleton.joint(distal)
    d = p2 - p1
    n = np.linalg.norm(d)
    if n < 0.05:
        raise NoPersonInView(f"no pointing ray: {proximal} and {distal} are {n * 100:.1f} cm apart")
    return PointingRay(p2, d / n, p1, p2, kind, side)


@dataclass(frozen=True)
class TargetEstimate:
    """The object nearest the ray (None if none qualifies), with every candidate's distances.

    ``distances``: d_k (m, point-to-line) and ``angles``: degrees, for objects in front of the hand.
    ``runner_up``: the second-best candidate; ``margin``: its score minus the best's (metric's unit);
    ``ambiguous``: the margin is below the configured threshold. ``status`` says why there is no
    target when there is none.
    """

    target: int | None
    distances: dict
    timestamp: float = 0.0
    angles: dict = field(default_factory=dict)
    runner_up: int | None = None
    margin: float | None = None
    ambiguous: bool = False
    status: str = ""

    def to_dict(self) -> dict:
        return {"target": self.target, "timestamp": self.timestamp, "ambiguous": self.ambiguous,
                "runner_up": self.runner_up, "margin": None if self.margin is None else round(self.margin, 5),
                "status": self.status,
                "distances": [{"index": k, "distance": round(float(v), 5),
                               "angle_deg": round(float(self.angles[k]), 3) if k in self.angles else None}
                              for k, v in sorted(self.distances.items())]}


@dataclass(frozen=True)
class AmbiguousTarget:
    """Two candidates too close to call; ``question`` is what to ask the user (in English); ``ray``: the
    pointing ray the question was asked about (base frame), what "the left one" is said against;
    ``axis``: "lateral" or "depth", how the two lie apart for the user (:func:`pair_axis`; the fusion
    asks in its own language by it)."""

    candidates: tuple[int, int]
    question: str
    margin: float
    ray: PointingRay | None = None
    axis: str | None = None


def select_target(ray: PointingRay, scene: Scene, action: str | None = None, max_distance: float = 0.25,
                  timestamp: float = 0.0, exclude: frozenset = frozenset(), metric: str = "line",
                  max_angle_deg: float = 25.0, ambiguity_margin: float | None = None) -> TargetEstimate:
    """Nearest object to the ray among objects in front of the hand (and graspable ones when picking).

    ``max_distance`` (m) and ``max_angle_deg``: objects further than these from the ray are not
    candidates. ``metric``: "line" ranks by d_k (the paper's), "angle" by the angle at the hand.
    ``ambiguity_margin``: flag the estimate when the runner-up is within this much (metres for
    "line", degrees for "angle"); None: never. ``exclude``: indices that cannot be this target.
    """
    if metric not in METRICS:
        raise ConfigError(f"unknown target metric {metric!r}; known: {', '.join(METRICS)}")
    objs = [o for o in scene.objects if (action not in PICKING_ACTIONS or o.graspable) and o.index not in exclude]
    if not objs:
        return TargetEstimate(None, {}, timestamp, status="no candidate object in the scene")
    centres = np.array([o.box_center for o in objs])
    rel = centres - ray.origin
    along = rel @ ray.direction
    d = point_line_distance(centres, ray.origin, ray.origin + ray.direction)
    # The angle is taken at the ray's proximal joint (the eye, elbow or shoulder): seen from the
    # fingertip, a near object's angle would swing with every centimetre the hand moves.
    along_p1 = (centres - ray.p1) @ ray.direction
    ang = np.degrees(np.arctan2(d, np.maximum(along_p1, 1e-9)))
    ahead = along > 0.0
    distances = {o.index: float(dk) for o, dk, a in zip(objs, d, ahead) if a}
    angles = {o.index: float(ak) for o, ak, a in zip(objs, ang, ahead) if a}
    return _ranked(angles if metric == "angle" else distances, distances, angles, timestamp, max_distance,
                   max_angle_deg, ambiguity_margin, "the ray passes near no candidate object in front of the hand")


def _ranked(score: dict, distances: dict, angles: dict, timestamp: float, max_distance: float, max_angle_deg: float,
            ambiguity_margin: float | None, none_status: str) -> TargetEstimate:
    """The estimate from per-object distances (m) and angles (deg): candidates within both limits,
    ranked by ``score``; ambiguous when the runner-up is within ``ambiguity_margin`` of the best."""
    cands = sorted((k for k in score if distances.get(k, np.inf) <= max_distance and angles.get(k, np.inf) <= max_angle_deg),
                   key=score.get)
    if not cands:
        return TargetEstimate(None, distances, timestamp, angles, status=none_status)
    runner = cands[1] if len(cands) > 1 else None
    margin = score[runner] - score[cands[0]] if runner is not None else None
    ambiguous = ambiguity_margin is not None and margin is not None and margin < ambiguity_margin
    return TargetEstimate(cands[0], distances, timestamp, angles, runner, margin, ambiguous)


def _user_axes(ray: PointingRay | None) -> tuple[np.ndarray, np.ndarray]:
    """(forward, right): horizontal unit vectors of a user facing along ``ray`` (base frame). Without
    a ray, the operator faces the robot (along base -x), as the vocabulary's directions assume."""
    fwd = np.array([-1.0, 0.0, 0.0]) if ray is None else np.array([ray.direction[0], ray.direction[1], 0.0])
    if np.linalg.norm(fwd) < 1e-6:
        fwd = np.array([-1.0, 0.0, 0.0])
    fwd = fwd / np.linalg.norm(fwd)
    return fwd, np.cross(fwd, [0.0, 0.0, 1.0])  # the user's right, facing along the ray


def pair_axis(ray: PointingRay, scene: Scene, a: int, b: int) -> str:
    """Whether two objects lie apart across the user's view ("lateral": their left/right) or along it
    ("depth": nearer/farther)."""
    pa, pb = scene.get(a).box_center, scene.get(b).box_center
    fwd, right = _user_axes(ray)
    lateral, depth = (pb - pa) @ right, (pb - pa) @ fwd
    return "lateral" if abs(lateral) >= abs(depth) else "depth"


def describe_pair(ray: PointingRay, scene: Scene, a: int, b: int, language: str | None = None) -> str:
    """Ask which of two objects is meant, in the user's terms (their left/right, nearer/farther), in
    ``language`` (a language pack's ``which.lateral`` / ``which.depth``; None: English)."""
    from ..language.packs import language_pack

    return language_pack(language).message(f"which.{pair_axis(ray, scene, a, b)}")


def resolve_choice(question: AmbiguousTarget, scene: Scene, choice, action: str | None = None,
                   colours: dict[int, str | None] | None = None) -> int | None:
    """The object an answer to "which one?" picks out, or None when it picks out none.

    choice: "left" / "right" / "nearer" / "farther" (between the two candidates, seen by the user
    facing along ``question.ray``), a colour word (the one candidate of that colour, by ``colours``:
    Γ index -> the colour the spoken feedback names it by), or ("number", N): object N of Γ (the
    index the view shows) when it is there and ``action`` may take it (picking: graspable).
    """
    if isinstance(choice, tuple) and len(choice) == 2 and choice[0] == "number":
        n = choice[1]
        if n not in scene:
            return None
        return n if action not in PICKING_ACTIONS or scene.get(n).graspable else None
    candidates = [c for c in question.candidates if c in scene]
    if len(candidates) < 2:
        return candidates[0] if candidates else None
    fwd, right = _user_axes(question.ray)
    origin = np.zeros(3) if question.ray is None else np.asarray(question.ray.origin)
    centre = {c: scene.get(c).box_center - origin for c in candidates}
    if choice in ("left", "right"):
        side = {c: float(centre[c] @ right) for c in candidates}
        return (min if choice == "left" else max)(candidates, key=side.get)
    if choice in ("nearer", "farther"):
        depth = {c: float(centre[c] @ fwd) for c in candidates}
        return (min if choice == "nearer" else max)(candidates, key=depth.get)
    if isinstance(choice, str) and colours:
        named = [c for c in candidates if colours.get(c) == choice]
        return named[0] if len(named) == 1 else None
    return None


def direction_angles(v) -> tuple[float, float]:
    """(azimuth, elevation) of a base-frame vector, degrees: azimuth counter-clockwise about the
    base z axis from +x (seen from above), elevation above the horizontal plane."""
    x, y, z = (float(c) for c in v)
    return float(np.degrees(np.arctan2(y, x))), float(np.degrees(np.arctan2(z, np.hypot(x, y))))


def angle_difference(a_deg: float, b_deg: float) -> float:
    """a − b wrapped into [−180, 180) degrees."""
    return (a_deg - b_deg + 180.0) % 360.0 - 180.0


def turned_ray(ray: PointingRay, azimuth_deg: float, elevation_deg: float) -> PointingRay:
    """``ray`` turned about its proximal joint ``p1`` (the eye, elbow or shoulder: where its angles
    are taken) by ``azimuth_deg`` about the base z axis and raised by ``elevation_deg`` (clamped short
    of straight up or down); the hand end ``origin`` moves onto the new line, as far from ``p1``."""
    if azimuth_deg == 0.0 and elevation_deg == 0.0:
        return ray
    az, el = direction_angles(ray.direction)
    az, el = np.radians(az + azimuth_deg), np.radians(np.clip(el + elevation_deg, -89.0, 89.0))
    d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    origin = ray.p1 + float(np.linalg.norm(ray.origin - ray.p1)) * d
    return PointingRay(origin, d, ray.p1, ray.p2, ray.kind, ray.arm)


def mean_ray(rays: list[PointingRay], weights) -> PointingRay:
    """Weighted mean of rays (origins and unit directions averaged, then renormalised)."""
    w = np.asarray(weights, float)
    w = w / w.sum()
    origin = np.einsum("i,ij->j", w, np.array([r.origin for r in rays]))
    d = np.einsum("i,ij->j", w, np.array([r.direction for r in rays]))
    d /= np.linalg.norm(d)
    p1 = np.einsum("i,ij->j", w, np.array([r.p1 for r in rays]))
    return PointingRay(origin, d, p1, origin, rays[-1].kind, rays[-1].arm)


#: The pseudo-counts a new operator starts with: even between the two ways people are known to aim
#: — along the line of sight (eye → fingertip) and along the forearm —, with a small share for the
#: shoulder → wrist line (it runs between the two, near the line of sight when the arm is raised, so
#: an even third would tilt the prior towards the eye), and small in all, so that after a handful of
#: confirmed targets the person's own ray dominates (docs/pointing.md).
PROFILE_PRIOR = {"eye_index": 0.45, "forearm": 0.45, "shoulder_wrist": 0.1}
#: A ray's offset is the mean of its residuals over the confirmed targets, shrunk towards none as if
#: this many targets with no offset had been seen: the posterior mean for a person's offset drawn
#: from N(0, τ²) seen through gestures of error σ, n₀ = σ²/τ², with σ ≈ 5° (the gesture error the
#: bench simulates) and τ ≈ 3° (an assumption: a few degrees, as Mayer et al. CHI 2018 report).
OFFSET_PRIOR_N = 3.0
#: A residual larger than this (degrees) says the ray was not aimed at the target (another aiming
#: style, a glance away): it teaches the weights, not the offset.
OFFSET_MAX_RESIDUAL_DEG = 12.0


@dataclass
class AimProfile:
    """How one person aims: pseudo-counts of confirmed targets per ray kind (a Dirichlet over
    :data:`MIXTURE_RAYS`, :data:`PROFILE_PRIOR` to start with). :meth:`weights` are the mixture's weights;
    :meth:`observe` adds one confirmed target's evidence, split over the rays by how well each one
    pointed at it. ``offset_sums``: per ray kind, [Σ azimuth residual (deg), Σ elevation residual
    (deg), targets] of the confirmed targets (:meth:`observe_offset`); :meth:`offset` is the ray's
    learned systematic offset. JSON with :meth:`to_dict` / :meth:`from_dict`."""

    counts: dict = field(default_factory=lambda: dict(PROFILE_PRIOR))
    confirmed: int = 0
    offset_sums: dict = field(default_factory=dict)

    def offset(self, kind: str) -> tuple[float, float]:
        """(azimuth, elevation) degrees to turn this person's ``kind`` ray by (base frame, as
        :func:`turned_ray`): the shrunk mean of its residuals, (0, 0) before any target."""
        s = self.offset_sums.get(kind)
        if not s:
            return 0.0, 0.0
        n = s[2] + OFFSET_PRIOR_N
        return s[0] / n, s[1] / n

    def observe_offset(self, kind: str, azimuth_deg: float, elevation_deg: float) -> bool:
        """One confirmed target's residual for the ``kind`` ray (the direction to the target minus
        the uncorrected ray's, degrees); False (and nothing learned) when it is too large to be an
        aiming offset (:data:`OFFSET_MAX_RESIDUAL_DEG`)."""
        if not np.hypot(azimuth_deg, elevation_deg) <= OFFSET_MAX_RESIDUAL_DEG:
            return False
        s = self.offset_sums.setdefault(kind, [0.0, 0.0, 0])
        s[0], s[1], s[2] = s[0] + float(azimuth_deg), s[1] + float(elevation_deg), s[2] + 1
        return True

    def weights(self) -> dict:
        total = sum(self.counts.get(k, 0.0) for k in MIXTURE_RAYS)
        return {k: self.counts.get(k, 0.0) / total for k in MIXTURE_RAYS}

    def leading(self) -> str:
        """The heaviest ray kind (the first of :data:`MIXTURE_RAYS` on a tie)."""
        w = self.weights()
        return max(MIXTURE_RAYS, key=lambda k: (w[k], -MIXTURE_RAYS.index(k)))

    def observe(self, angles_deg: dict, spread_deg: float) -> None:
        """One confirmed target: ``angles_deg`` from each ray kind's (filtered) ray to it."""
        w = self.weights()
        like = {k: w[k] * float(np.exp(-0.5 * (angles_deg[k] / spread_deg) ** 2)) for k in MIXTURE_RAYS if k in angles_deg}
        total = sum(like.values())
        if not like or not total > 0:
            return
        for k, v in like.items():
            self.counts[k] = self.counts.get(k, 0.0) + v / total
        self.confirmed += 1

    def to_dict(self) -> dict:
        return {"counts": {k: round(float(v), 4) for k, v in self.counts.items()}, "confirmed": self.confirmed,
                "weights": {k: round(v, 4) for k, v in self.weights().items()},
                "offset_sums": {k: [round(v[0], 4), round(v[1], 4), int(v[2])] for k, v in self.offset_sums.items()},
                "offsets_deg": {k: [round(a, 2) for a in self.offset(k)] for k in self.offset_sums}}

    @classmethod
    def from_dict(cls, data, source: str = "aim profile") -> AimProfile:
        counts = data.get("counts") if isinstance(data, dict) else None
        if not isinstance(counts, dict) or set(counts) - set(MIXTURE_RAYS) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < 1e9 for v in counts.values()) \
                or not sum(counts.values()) > 0:
            raise ConfigError(f"{source}: counts: expected non-negative numbers for {', '.join(MIXTURE_RAYS)}")
        confirmed = data.get("confirmed", 0)
        if isinstance(confirmed, bool) or not isinstance(confirmed, int) or not 0 <= confirmed < 10 ** 9:
            raise ConfigError(f"{source}: confirmed: expected a count of targets, got {confirmed!r}")
        sums = data.get("offset_sums", {})  # absent in profiles saved before offsets were learned
        if not isinstance(sums, dict) or set(sums) - set(MIXTURE_RAYS) or not all(
                isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                            and abs(x) < 1e9 for x in v) and v[2] >= 0
                and float(v[2]).is_integer() for v in sums.values()):
            raise ConfigError(f"{source}: offset_sums: expected [azimuth sum, elevation sum, count] per ray of "
                              f"{', '.join(MIXTURE_RAYS)}")
        return cls({k: float(counts.get(k, 0.0)) for k in MIXTURE_RAYS}, confirmed,
                   {k: [float(v[0]), float(v[1]), int(v[2])] for k, v in sums.items()})


def mixture_angles(angles_by_kind: dict, weights: dict, spread_deg: float) -> dict:
    """Per object, the soft minimum of its angles (deg) from the rays: the angle θ* with
    exp(−θ*²/2s²) = Σ_k w_k exp(−θ_k²/2s²) (an object a ray does not see counts 90° for it)."""
    objs = set().union(*(a.keys() for a in angles_by_kind.values())) if angles_by_kind else set()
    kinds = [k for k in angles_by_kind if weights.get(k, 0.0) > 0]
    total_w = sum(weights[k] for k in kinds)
    out = {}
    for o in objs:
        like = sum(weights[k] / total_w * np.exp(-0.5 * (angles_by_kind[k].get(o, 90.0) / spread_deg) ** 2) for k in kinds)
        out[o] = float(spread_deg * np.sqrt(max(0.0, -2.0 * np.log(max(like, 1e-300)))))
    return out


@dataclass(frozen=True)
class TrackerConfig:
    """How rays are made, compared, filtered and locked (seconds, metres, degrees).

    ``ray="mixture"``: all of :data:`MIXTURE_RAYS`, weighed by the operator's :class:`AimProfile`
    (angles; ``mixture_spread_deg`` is the soft minimum's width, ``mixture_evidence_deg`` how sharply
    a confirmed target tells the rays apart; ``learn_offsets``: each ray turned by the operator's
    learned offset). Defaults: the mixture of the extended arm's rays,
    angular distance, a Gaussian of
    ``sigma_s`` around the approval word over [t − before, t + after], a highlight that changes
    after ``dwell_frames`` consecutive frames, and ambiguity below ``ambiguity_margin``.
    ``filtered=False`` gives the paper's behaviour: a majority over the per-frame targets.
    """

    ray: str = "mixture"
    arm: str = "auto"
    eye: str = "right"
    metric: str = "angle"
    max_distance: float = 0.25
    max_angle_deg: float = 25.0
    ambiguity_margin: float | None = 1.5  # degrees; a wider margin asks more often and errs less (docs/notes/ambiguity-margin.md)
    #: Ray "mixture": the margin (degrees) once the operator's profile holds ``adapted_after``
    #: confirmed targets (None: ``ambiguity_margin`` throughout). Wider, because an adapted
    #: operator's remaining errors are the aim noise between neighbours, which only asking catches
    #: (docs/pointing.md#the-margin-for-an-adapted-operator).
    adapted_ambiguity_margin: float | None = 3.0
    adapted_after: int = 4
    filtered: bool = True
    window_before: float = 0.40
    window_after: float = 0.15
    sigma_s: float = 0.15
    dwell_frames: int = 5
    history_s: float = 10.0
    mixture_spread_deg: float = 8.0
    mixture_evidence_deg: float = 2.5
    #: Learn and apply each ray's systematic offset for this operator (ray "mixture").
    learn_offsets: bool = True

    def __post_init__(self) -> None:
        if self.ray not in RAY_CHOICES:
            raise ConfigError(f"TrackerConfig.ray: unknown ray {self.ray!r}; known: {', '.join(RAY_CHOICES)}")
        if self.ray == "mixture" and self.metric != "angle":
            raise ConfigError("TrackerConfig: ray 'mixture' weighs angles: use metric 'angle'")
        if not (0 < self.mixture_spread_deg <= 45 and 0 < self.mixture_evidence_deg <= 45):
            raise ConfigError("TrackerConfig.mixture_spread_deg / mixture_evidence_deg: expected degrees in (0, 45]")
        if self.arm not in ARMS:
            raise ConfigError(f"TrackerConfig.arm: unknown arm {self.arm!r}; known: {', '.join(ARMS)}")
        if self.eye not in ("right", "left", "mid"):
            raise ConfigError("TrackerConfig.eye: expected 'right', 'left' or 'mid'")
        if self.metric not in METRICS:
            raise ConfigError(f"TrackerConfig.metric: unknown metric {self.metric!r}; known: {', '.join(METRICS)}")
        if self.ambiguity_margin is not None and not self.ambiguity_margin >= 0:
            raise ConfigError("TrackerConfig.ambiguity_margin must be >= 0 (or None to never ask)")
        if self.adapted_ambiguity_margin is not None and not 0 <= self.adapted_ambiguity_margin <= 45:
            raise ConfigError("TrackerConfig.adapted_ambiguity_margin: expected degrees in [0, 45] (or None: "
                              "ambiguity_margin throughout)")
        if isinstance(self.adapted_after, bool) or not isinstance(self.adapted_after, int) or self.adapted_after < 0:
            raise ConfigError("TrackerConfig.adapted_after: expected a count of confirmed targets >= 0")
        if not (self.window_before >= 0 and self.window_after >= 0 and self.sigma_s > 0):
            raise ConfigError("TrackerConfig: windows must be >= 0 s and sigma_s > 0 s")
        if self.dwell_frames < 1:
            raise ConfigError("TrackerConfig.dwell_frames must be >= 1")

    @classmethod
    def paper(cls) -> TrackerConfig:
        """The paper's: right forearm, point-to-line distance, majority vote, never asks."""
        return cls(ray="forearm", arm="right", metric="line", ambiguity_margin=None, adapted_ambiguity_margin=None,
                   filtered=False, window_before=0.30, window_after=0.10, dwell_frames=1)


def margin_for(config: TrackerConfig, profile: AimProfile) -> float | None:
    """The ambiguity margin a tracker of ``config`` uses for the operator of ``profile`` (degrees for
    the angle metric; None: never ask): ``adapted_ambiguity_margin`` once the profile holds
    ``adapted_after`` confirmed targets (ray "mixture"), else ``ambiguity_margin``."""
    c = config
    if c.ambiguity_margin is None or c.adapted_ambiguity_margin is None or c.ray != "mixture" \
            or profile.confirmed < c.adapted_after:
        return c.ambiguity_margin
    return c.adapted_ambiguity_margin


#: How the view and records name each ray kind.
RAY_NAMES = {"eye_index": "eye → fingertip", "forearm": "forearm", "shoulder_wrist": "shoulder → wrist"}


def aim_summary(config: TrackerConfig, profile: AimProfile) -> dict:
    """How the tracker reads this operator now, for the view and the records: ``confirmed``
    targets, the rays' ``weights``, the ``leading`` ray kind and its learned ``offset_deg``
    (azimuth, elevation, degrees), the ``margin_deg`` in use, and a one-line ``text``."""
    margin = margin_for(config, profile)
    ask = "never asks" if margin is None else f"asks within {margin:g}°"
    if config.ray != "mixture":
        return {"ray": config.ray, "confirmed": profile.confirmed, "margin_deg": margin,
                "text": f"reads the {RAY_NAMES.get(config.ray, config.ray)} ray; {ask}"}
    w, leading = profile.weights(), profile.leading()
    offset = profile.offset(leading) if config.learn_offsets else (0.0, 0.0)
    if profile.confirmed == 0:  # nothing learnt: say the prior, not a "leading" ray it does not have
        text = "a new operator: " + ", ".join(f"{RAY_NAMES[k]} {100 * w[k]:.0f} %" for k in MIXTURE_RAYS)
    else:
        text = (f"aims along {RAY_NAMES[leading]} ({100 * w[leading]:.0f} %), {profile.confirmed} "
                f"target{'s' if profile.confirmed != 1 else ''} confirmed")
    if config.learn_offsets and np.hypot(*offset) >= 0.5:
        text += f", turned {offset[0]:+.1f}° / {offset[1]:+.1f}°"
    return {"ray": "mixture", "confirmed": profile.confirmed, "weights": {k: round(v, 3) for k, v in w.items()},
            "leading": leading, "offset_deg": [round(offset[0], 2), round(offset[1], 2)], "margin_deg": margin,
            "text": f"{text}; {ask}"}


class TargetTracker:
    """Per-frame rays over the last ``history_s`` seconds; the target at a given time for an action."""

    def __init__(self, scene: Scene, config: TrackerConfig | None = None, profile: AimProfile | None = None,
                 **overrides):
        self.scene = scene
        self.config = config or TrackerConfig(**overrides)
        if config is not None and overrides:
            raise ConfigError("TargetTracker: give a TrackerConfig or keyword overrides, not both")
        #: How this operator aims (ray "mixture"); shared with the loop, which keeps it over a session.
        self.profile = profile if profile is not None else AimProfile()
        self._frames: deque = deque()  # (t, ray or None)
        self._mix: deque = deque()  # (t, {kind: ray}) per frame with a pointing arm (ray "mixture")
        self.highlight: int | None = None  # the steady per-frame target, for display
        self.last_ray: PointingRay | None = None  # the ray of the latest frame (None: no pointing arm)
        self._challenger: tuple[int | None, int] = (None, 0)
        self.status = "no frame yet"

    @property
    def recent_rays(self) -> tuple[tuple[float, PointingRay | None], ...]:
        """(time s, ray in the base frame, or None where the frame had no pointing arm) per frame
        kept, oldest first: the last ``history_s`` seconds."""
        return tuple(self._frames)

    def reset(self) -> None:
        """Forget every frame and the highlight, as a new gesture on the same Γ starts."""
        self._frames.clear()
        self._mix.clear()
        self.highlight, self.last_ray, self._challenger = None, None, (None, 0)
        self.status = "no frame yet"

    @property
    def mixture(self) -> bool:
        return self.config.ray == "mixture"

    @property
    def margin(self) -> float | None:
        """The ambiguity margin in use (degrees for the angle metric; None: never ask):
        :func:`margin_for` this config and operator."""
        return margin_for(self.config, self.profile)

    def display_kind(self) -> str:
        """The ray drawn and kept per frame: the configured one, or the mixture's heaviest."""
        return self.profile.leading() if self.mixture else self.config.ray

    def rays_of(self, skeleton_base: Skeleton) -> dict:
        """{kind: ray} of every ray the tracker weighs (one for a single-ray config)."""
        c = self.config
        if not self.mixture:
            return {c.ray: pointing_ray(skeleton_base, c.ray, c.arm, c.eye)}
        out, first_error = {}, None
        for kind in MIXTURE_RAYS:
            try:
                ray = pointing_ray(skeleton_base, kind, c.arm, c.eye)
            except PerceptionError as exc:
                first_error = first_error or exc
                continue
            out[kind] = turned_ray(ray, *self.profile.offset(kind)) if c.learn_offsets else ray
        if not out:
            raise first_error
        return out

    def ray_of(self, skeleton_base: Skeleton) -> PointingRay:
        rays = self.rays_of(skeleton_base)
        return rays.get(self.display_kind()) or next(iter(rays.values()))

    def select(self, ray, action: str | None, timestamp: float = 0.0,
               exclude: frozenset = frozenset()) -> TargetEstimate:
        """The estimate from one ray, or (ray "mixture") from a {kind: ray} dict."""
        c = self.config
        if isinstance(ray, dict):
            return self._select_mixture(ray, action, timestamp, exclude)
        return select_target(ray, self.scene, action, c.max_distance, timestamp, exclude, c.metric,
                             c.max_angle_deg, c.ambiguity_margin)

    def _select_mixture(self, rays: dict, action, timestamp: float, exclude: frozenset) -> TargetEstimate:
        c = self.config
        per_kind = {k: select_target(r, self.scene, action, float("inf"), timestamp, exclude, "angle", 90.0, None)
                    for k, r in rays.items()}
        angles = mixture_angles({k: e.angles for k, e in per_kind.items()}, self.profile.weights(),
                                c.mixture_spread_deg)
        distances: dict = {}
        for e in per_kind.values():
            for o, d in e.distances.items():
                distances[o] = min(d, distances.get(o, float("inf")))
        return _ranked(angles, distances, angles, timestamp, c.max_distance, c.max_angle_deg, self.margin,
                       "the rays pass near no candidate object in front of the hand")

    def confirm(self, t: float, target: int) -> None:
        """The operator confirmed ``target`` (pointed at around ``t``): evidence of how they aim,
        for the mixture's weights (nothing for a single-ray config)."""
        if not self.mixture:
            return
        rays = self._mean_rays(t)
        if not rays:
            return
        angles = {}
        for k, r in rays.items():
            est = select_target(r, self.scene, None, float("inf"), t, frozenset(), "angle", 90.0, None)
            if target in est.angles:
                angles[k] = est.angles[target]
        # Offsets from the residuals before this target is counted in the weights: the rays were
        # turned by the offsets learned so far, so the uncorrected residual adds them back.
        offsets = {k: self.profile.offset(k) for k in rays} if self.config.learn_offsets else {}
        self.profile.observe(angles, self.config.mixture_evidence_deg)
        if not offsets or target not in {o.index for o in self.scene.objects}:
            return
        centre = self.scene.get(target).box_center
        for k, r in rays.items():
            want_az, want_el = direction_angles(np.asarray(centre) - r.p1)
            got_az, got_el = direction_angles(r.direction)
            self.profile.observe_offset(k, angle_difference(want_az, got_az) + offsets[k][0],
                                        want_el - got_el + offsets[k][1])

    def _mean_rays(self, t: float) -> dict:
        c = self.config
        frames = [(ft, rays) for ft, rays in self._mix if t - c.window_before <= ft <= t + c.window_after]
        out = {}
        for kind in MIXTURE_RAYS:
            got = [(ft, r[kind]) for ft, r in frames if kind in r]
            if got:
                w = [np.exp(-0.5 * ((ft - t) / c.sigma_s) ** 2) for ft, _ in got]
                out[kind] = mean_ray([r for _, r in got], w)
        return out

    def update(self, skeleton_base: Skeleton | None, timestamp: float | None = None) -> TargetEstimate:
        """Add one frame; returns this frame's estimate for a generic action, with ``target`` the steady
        highlight. A frame without a usable pointing arm gives no target and a status, not an error."""
        t = skeleton_base.timestamp if skeleton_base is not None else float(timestamp or 0.0)
        rays = None
        try:
            if skeleton_base is None:
                raise NoPersonInView("nobody in view")
            rays = self.rays_of(skeleton_base)
            ray = rays.get(self.display_kind()) or next(iter(rays.values()))
        except PerceptionError as exc:
            ray, self.status = None, str(exc)
        self._frames.append((t, ray))
        if self.mixture and rays:
            self._mix.append((t, rays))
        self.last_ray = ray
        while self._frames and self._frames[0][0] < t - self.config.history_s:
            self._frames.popleft()
        while self._mix and self._mix[0][0] < t - self.config.history_s:
            self._mix.popleft()
        if ray is None:
            self.highlight, self._challenger = None, (None, 0)
            return TargetEstimate(None, {}, t, status=self.status)
        est = self.select(rays if self.mixture else ray, None, t)
        self.status = est.status or ("ambiguous" if est.ambiguous else "pointing")
        self._dwell(est.target)
        return TargetEstimate(self.highlight, est.distances, t, est.angles, est.runner_up, est.margin,
                              est.ambiguous, est.status)

    def _dwell(self, winner: int | None) -> None:
        if winner == self.highlight:
            self._challenger = (None, 0)
            return
        who, n = self._challenger
        n = n + 1 if who == winner else 1
        self._challenger = (winner, n)
        if self.highlight is None or n >= self.config.dwell_frames:
            self.highlight, self._challenger = winner, (None, 0)

    def window(self, t: float) -> list[tuple[float, PointingRay]]:
        c = self.config
        return [(ft, r) for ft, r in self._frames if r is not None and t - c.window_before <= ft <= t + c.window_after]

    def estimate_at(self, t: float, action: str | None, exclude: frozenset = frozenset()) -> TargetEstimate | None:
        """The filtered estimate at ``t`` (weighted mean ray of the window); None without frames."""
        if self.mixture:
            rays = self._mean_rays(t)
            return self._select_mixture(rays, action, t, exclude) if rays else None
        frames = self.window(t)
        if not frames:
            return None
        w = [np.exp(-0.5 * ((ft - t) / self.config.sigma_s) ** 2) for ft, _ in frames]
        return self.select(mean_ray([r for _, r in frames], w), action, t, exclude)

    def target_at(self, t: float, action: str, exclude: frozenset = frozenset()) -> int | AmbiguousTarget | None:
        """The target for ``action`` at time ``t``: an index, an :class:`AmbiguousTarget`, or None."""
        if not self.config.filtered:
            votes = Counter()
            for ft, ray in self.window(t):
                est = self.select(ray, action, ft, exclude)
                if est.target is not None:
                    votes[est.target] += 1
            return votes.most_common(1)[0][0] if votes else None
        est = self.estimate_at(t, action, exclude)
        if est is None or est.target is None:
            return None
        if est.ambiguous:
            ray = self.window(t)[-1][1]
            axis = pair_axis(ray, self.scene, est.target, est.runner_up)
            return AmbiguousTarget((est.target, est.runner_up),
                                   describe_pair(ray, self.scene, est.target, est.runner_up), est.margin, ray, axis)
        return est.target
