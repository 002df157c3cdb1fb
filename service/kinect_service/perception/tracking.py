"""Ramey et al.'s cluster tracking: objects as histories of appearances, matched by box and shape.

Fed only by what the clusters JSON carries (:class:`~.payload.Observation`), so it runs in the
separate tracker process. Per frame, for every cluster C and every kept appearance Oⁱ of every live
object O:

* the **rough estimator** ``d_bbox = (|TL_C − TL_Oⁱ|₁ + |BR_C − BR_Oⁱ|₁) / image diagonal``;
* the **accurate comparator** ``d22(C, Oⁱ) / 32`` on the 32×32 masks (:mod:`.hausdorff`);
* each weighted by the appearance's age, ``d · (1 + age/τ)``, the age from the frames' device
  timestamps (60 MHz ticks, unwrapped) — never the host clock;
* ``d_final = d_bbox + d22``; the appearances are visited by increasing d_bbox and the visit stops at
  the first whose d_bbox alone is not below the best d_final so far (the paper's early stop; the
  threshold bounds it too, since nothing above it can match).

A cluster's best object is a match when its d_final is below ``match_threshold``. An object gets at
most one cluster per frame: pairs are taken greedily by increasing d_final, and a cluster whose best
object was taken looks again among the others (beyond the paper: of clusters wanting one object
whose boxes overlap by half the smaller one's at one depth, the largest takes it, ``RIVAL_OVERLAP``).
Unmatched clusters start new objects; objects not seen for ``forget_s`` are forgotten.

Beyond the paper, switchable, using the 3-D centroids the clusters carry:

* **3-D gate** (``gate_m``, ``gate_mps``): an appearance can only match a cluster whose 3-D centroid
  lies within ``gate_m + gate_mps · age`` of its own, so a cluster at 4 m never takes the track of a
  person at 2.5 m because their boxes overlap; for an object seen for ``STILL_S`` or longer that
  never moved (``STILL_M``) — a crate, a patch of wall — the gate grows at ``STILL_MPS`` from when
  it was last seen instead: hidden behind a passer, it does not walk off onto someone's legs;
* **re-identification** (``reidentify``): an object first seen less than ``reidentify_s`` ago whose
  cluster matches an older object not seen in this frame (d_bbox + d22 + the depth difference
  times ``reidentify_depth_weight`` below ``reidentify_threshold``, its 3-D centroid within
  ``reidentify_m`` of one of the older object's appearances, its depth within
  ``REIDENTIFY_DEPTH_M``, the two not seen side by side for longer than ``reidentify_overlap_s``)
  is folded into that older object, which keeps its id; an established older object goes before a
  young one. This re-attaches a person to their track after someone walked in front of them: during
  the occlusion the emerging part of them is a new cluster while the vanishing part still carries
  the old object. A cluster within the rows of a view of the older object (legs below an occluder)
  is measured across and in depth only; an established object unseen for ``HIDDEN_S``, seen last
  across a nearer cluster from this one, is compared as if it had walked behind it to here. Someone
  who walked out at a side border is a candidate, for ``reenter_s``, for what comes in alone at
  that border (or in new pieces one above the other).

And, beyond the paper, for things that an occluder or the image border cuts into pieces:

* **pieces share an object** (``share_pieces``): a cluster whose best object was taken by a piece
  of the same thing — stacked above or below it at its depth, or on the other side of a nearer
  cluster that cuts the two apart — takes that object too, as does an unmatched cluster entering
  at a side border with a matched one there, a small cluster inside a much larger one's box
  at its depth (a patch of wall between someone's legs), and an unmatched cluster overlapping a
  matched one's lower part at its depth, or the other way round (a trailing leg behind the body,
  or the body above the legs that kept the object). The object keeps only its largest piece's
  appearance, and its published track is the box around all its pieces;
* **pieces joined again** (``absorb_pieces``): objects that vanish into a cluster (their last box
  inside it, at its depth) were pieces of what it shows whole; the oldest of them keeps its id;
* **parts coming off** (``continue_pieces``): an unmatched cluster inside an object's box of the
  previous frame, at its depth, and above or below that object's clusters of this frame, keeps
  that object;
* **pieces seen touching join** (``join_pieces``): two objects whose clusters touch one above the
  other at one depth, never seen beside each other, are one: the younger folds into the older. So
  are two stacked at one depth whose gap a nearer cluster covers (an arm across someone's middle),
  once the older of them was first seen more than ``reidentify_s`` ago, and two on either side of
  a passer when the younger was first seen inside the older one's box of the frame before
  (``SPLIT_BORN_INSIDE``: the side of someone a passer in front of them let come out).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from .clusters import MASK_SIZE
from .hausdorff import ShapeMask
from .payload import Observation

__all__ = ["TICKS_PER_S", "FrameTracks", "SelectionError", "Tracker", "TrackingParams"]

log = logging.getLogger(__name__)

TICKS_PER_S = 60_000_000  # the Kinect's device clock
#: pixel selection: score added per pixel of a cluster's box side (see Tracker.select_pixel)
SELECT_SIZE_PX = 0.05
#: target inheritance: the covering cluster's box is at most this many times the target's box, and
#: covers at most this share of the image (walls and floors are not the rest of a person)
INHERIT_MAX_GROWTH = 20.0
INHERIT_MAX_SHARE = 0.4
#: target inheritance: the covering cluster's depth is within this (metres, plus ``gate_mps`` · age) —
#: its own reach, not the 3-D gate's: a selection on someone walking in merged with the crate they
#: pass must still find them 0.3-0.4 m in front of it
INHERIT_DEPTH_M = 0.5
#: re-identification: two clusters stacked one above the other within this depth are pieces of one thing
STACKED_M = 0.3
#: the 3-D gate of an object seen for STILL_S or longer that never moved more than STILL_M from where
#: it was first seen grows at STILL_MPS from when it was last seen (not at ``gate_mps`` with each
#: appearance's age): a crate does not walk
STILL_M = 0.3
STILL_S = 2.0
STILL_MPS = 0.25
#: a track whose cluster jumps this far (metres) between appearances has moved on to another thing
MOVED_ON_M = 0.5
#: re-identification's motion: a track's velocity is fitted over its appearances of its last
#: MOTION_S seconds (spanning at least MOTION_MIN_S), capped at MOTION_MAX_MPS (walking), and
#: extrapolated at most MOTION_HORIZON_S
MOTION_S = 0.5
MOTION_MIN_S = 0.2
MOTION_MAX_MPS = 2.0
MOTION_HORIZON_S = 2.0
#: pieces joined again: a piece's last box lies this much inside the whole's
ABSORB_SHARE = 0.8
#: the two sides of a thing cut in two: how far the occluder may fall short of the gap, pixels
SPLIT_SLACK_PX = 4
#: pieces entering at a side border: their depths agree within this share of the depth
ENTERING_DEPTH_SHARE = 0.04
#: pieces sharing an object may be stacked with only this share of the narrower one's width in common
#: (a leg a stride puts beside the body above it); negative: apart across by up to that share (an
#: occluder's slanting edge leaves a torso's sliver beside the legs below it, not above them)
SHARE_ACROSS = -0.25
#: re-identification: an older object seen in the frame only on a piece under this share of a new
#: object's cluster (by area), and once at least ONCE_SIZE times that cluster's size, may take it in
#: (not a cluster at the image border: cut by it, its shape says too little)
ON_PIECE = 0.3
ONCE_SIZE = 0.7
#: two boxes one above the other touch when the vertical gap between them is at most this many pixels
#: (the edge between a torso and its legs)
TOUCH_PX = 8
#: a part coming off may overlap the object's other clusters by this share of the shorter one's
#: height and still count as above or below them (an arm hanging beside the legs)
CONTINUE_OVERLAP = 0.5
#: re-identification: a new object's cluster is at most this far in depth from where an older object
#: was seen, or would be now had it walked on (a person's leg is not the crate they walk past)
REIDENTIFY_DEPTH_M = 0.3
#: matching: clusters whose boxes share this much of the smaller one's, at one depth (STACKED_M),
#: wanting one object, are parts of one thing: the largest takes the object
RIVAL_OVERLAP = 0.5
#: re-identification behind an occluder: an object unseen for this long may have walked behind a
#: nearer cluster to the other side of it
HIDDEN_S = 0.4
_ACROSS = np.array([1.0, 0.0, 1.0, 0.0])  # a box's x coordinates
#: a small cluster lying mostly (ABSORB_SHARE) inside the box of one with at least ENCLOSING_AREA
#: times its pixels, their depths within ENCLOSED_DEPTH_M (under the edges' 0.2 m: only the nearer
#: thing in between parts them), is a piece of that one: a patch of wall between someone's legs
ENCLOSING_AREA = 5.0
ENCLOSED_DEPTH_M = 0.1
#: two clusters at one depth (STACKED_M), one overlapping the other's lower part (BEHIND_ACROSS of
#: the narrower one's width, BEHIND_DOWN of the shorter one's height, its top below BEHIND_TOP of the
#: other's height), neither BEHIND_AREA times the other's pixels (a patch of a much larger thing is
#: the rule above's), are pieces of one thing: a trailing leg a stride sets behind the body
BEHIND_ACROSS = 0.75
BEHIND_DOWN = 0.5
BEHIND_TOP = 0.25
BEHIND_AREA = 5.0
#: an object first seen (within ``reidentify_s``) with this share of its box inside an older one's
#: box of the frame before, the two on either side of a passer since (:func:`_split`), is a piece of
#: the older one: the side of a person a passer in front of them let come out
SPLIT_BORN_INSIDE = 0.8
#: an object first seen at most ALIGNED_NEW_S ago, in a frame without a view of an older one, and
#: stacked on it at one depth sharing ALIGNED_ACROSS of the narrower one's width (however much the
#: two overlap up and down), is a piece of it: someone half hidden coming out in two pieces
ALIGNED_ACROSS = 0.9
ALIGNED_NEW_S = 0.1


class SelectionError(LookupError):
    """A target selection that names no live track, or a pixel when there are no clusters."""

    def __init__(self, message: str, field: str) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True, slots=True)
class TrackingParams:
    """Tracking parameters; :meth:`from_mapping` refuses unknown keys.

    Attributes:
        match_threshold: a cluster matches an object when its d_final is below this (the paper: 0.8).
        tau_s: the age weighting's time constant, seconds: d · (1 + age/τ).
        forget_s: objects not seen for this long are forgotten, seconds.
        tentative_seen, tentative_forget_s: objects seen fewer than ``tentative_seen`` times (passing
            fragments) are forgotten after ``tentative_forget_s`` instead, so they do not linger as
            candidates for what comes back later.
        history: appearances kept per object (the newest).
        width, height: the image size, pixels (its diagonal normalises d_bbox).
        gate_m, gate_mps: the 3-D gate (see the module doc), metres and metres per second; gate_m
            None = no gate (the paper).
        reidentify: fold new objects into older unseen ones that match them (see the module doc).
        reidentify_s: how long an object counts as new, seconds.
        reidentify_threshold: d_bbox + d22 (not age-weighted) + the depth term below which a new
            object is folded into an older one.
        reidentify_depth_weight: the depth term: this times the difference in depth, metres, between
            the cluster and the appearance (or where the appearance's object was heading), 0 = off.
            A patch of wall between someone's legs and a person 0.45 m in front of it can have much
            the same box and shape; their depths tell them apart.
        reidentify_m: and only if its cluster's 3-D centroid is within this of one of the older
            object's kept appearances, metres (however long ago that was).
        reidentify_overlap_s: and only if the two were seen together for at most this long, not
            counting frames where their clusters were stacked one above the other at one depth
            (pieces of one person an occluder cut in two); two people side by side add up.
            Nothing folds into the target's track before the target was once seen whole.
        reenter_s: an object forgotten while its last box touched a side border (someone who walked
            out of the image) stays, for up to this long after it was last seen, a candidate for
            re-identification — only by a cluster that comes in at that same border; seconds, None
            = off (forgotten like the rest).
        reidentify_motion: the radius ``reidentify_m`` is also drawn around where each of the older
            object's appearances would be now had the object kept its velocity (fitted over its
            last 0.5 s, at most 2 m/s, extrapolated at most 2 s): someone who walked on behind an
            occluder comes out further along.
        absorb_pieces: objects seen in the previous frame and not in this one whose last box lies
            ≥ 80 % inside a cluster's box at its depth (``STACKED_M``), and never seen beside its
            object for longer than ``reidentify_overlap_s``, were pieces of it: the oldest of them
            and the cluster's object keeps its id, the cluster takes it, the others end.
        share_pieces: pieces of one thing may share an object in a frame (see the module doc):
            stacked, or split by a nearer cluster that covers the gap between them, or entering at a
            side border at depths within 4 %, or a small cluster inside a much larger one's box at
            its depth (``ENCLOSING_AREA``, ``ENCLOSED_DEPTH_M``), or one overlapping the other's
            lower part at its depth (``BEHIND_ACROSS``); the object keeps its largest piece's
            appearance.
        continue_pieces: a cluster that comes off another (a part of it, or what is left of someone
            walking out of the image) keeps that one's object: an unmatched cluster lying mostly
            (``ABSORB_SHARE``) inside an object's box of the previous frame (around its clusters at
            this one's depth, ``STACKED_M``), and above or below the object's other clusters in this
            frame (never beside them: two people who stood as one and part are two).
        join_pieces: two objects whose clusters touch one above the other at one depth (a vertical
            gap of at most ``TOUCH_PX``, overlapping by at most ``CONTINUE_OVERLAP`` of the shorter
            one's height, depths within ``STACKED_M``), never seen beside each other for longer than
            ``reidentify_overlap_s``, are pieces of one thing: the younger is folded into the older.
            Likewise two stacked at any gap that a cluster nearer than both (by ``STACKED_M``)
            covers, once the older was first seen more than ``reidentify_s`` ago (before that, the
            pieces of someone coming out from behind a passer would join into a new object, which
            then takes what comes out whole from the person's own older track).
        position_weight: beyond the paper: d_final also adds this times the distance in metres
            between the cluster's and the appearance's 3-D centroids (age-weighted like the rest), so
            of two objects whose boxes both fit a cluster the one at its depth wins; 0 = off.
        inherit_target: beyond the paper: when a larger cluster covers the target's box (≥ 60 %)
            at its depth (depths within ``INHERIT_DEPTH_M``), the target follows that cluster's track: a fragment
            the user clicked, grown into (or lying on) the whole person. Only for ``inherit_s``
            seconds after a selection: later, a cluster covering the target is someone walking
            into them, not the rest of them.
        reacquire: beyond the paper: the tracker keeps a model of the target — its last
            ``reacquire_views`` whole views (boxes clear of the image border, not much smaller than
            the others) — and when the target's own cluster does not fit that model (d_bbox + d22
            at or above ``reacquire_threshold``) or is missing, the cluster of another track that
            fits it, within ``reacquire_m + reacquire_mps · t`` (at most ``reacquire_max_m``) of
            the target's last whole view (t seconds ago), becomes the target: the person the user
            picked, come back into view on a track that a fragment of them started, while their old
            track lives on in a piece.
        merge_hold_s, merge_growth: a cluster whose area is more than ``merge_growth`` times the
            median area of its object's kept appearances (the object run together with another
            one, see the module doc) keeps the object alive and its id but adds no appearance, for
            up to ``merge_hold_s`` after the object's last kept appearance; seconds, None = off (the
            paper).
    """

    match_threshold: float = 0.8
    tau_s: float = 1.0
    forget_s: float = 8.0
    tentative_seen: int = 15
    tentative_forget_s: float = 0.5
    history: int = 20
    width: int = 640
    height: int = 480
    gate_m: float | None = 0.3
    gate_mps: float = 2.0
    reidentify: bool = True
    reidentify_s: float = 1.0
    reidentify_threshold: float = 0.7
    reidentify_depth_weight: float = 1.25
    reidentify_m: float = 0.7
    reidentify_overlap_s: float = 0.2
    reenter_s: float | None = 30.0
    reidentify_motion: bool = True
    absorb_pieces: bool = True
    merge_hold_s: float | None = None
    merge_growth: float = 1.8
    position_weight: float = 1.0
    inherit_target: bool = True
    inherit_s: float = 2.0
    reacquire: bool = True
    reacquire_threshold: float = 0.4
    reacquire_m: float = 0.5
    reacquire_mps: float = 1.5
    reacquire_max_m: float = 2.5
    reacquire_views: int = 30
    share_pieces: bool = True
    continue_pieces: bool = True
    join_pieces: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.reidentify_overlap_s, bool) or not isinstance(self.reidentify_overlap_s, int | float) \
                or not 0 <= self.reidentify_overlap_s < math.inf:
            raise ValueError(f"reidentify_overlap_s must be a number of seconds >= 0, got {self.reidentify_overlap_s!r}")
        for name in ("match_threshold", "tau_s", "forget_s", "tentative_forget_s", "reidentify_s", "reidentify_threshold", "reidentify_m",
                     "gate_m", "gate_mps", "merge_hold_s", "reenter_s", "merge_growth", "inherit_s", "reacquire_threshold",
                     "reacquire_m", "reacquire_mps", "reacquire_max_m"):
            value = getattr(self, name)
            if value is None and name in ("gate_m", "merge_hold_s", "reenter_s"):
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < math.inf:
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        for name in ("history", "width", "height", "tentative_seen", "reacquire_views"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        for name in ("position_weight", "reidentify_depth_weight"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value < math.inf:
                raise ValueError(f"{name} must be a number >= 0, got {value!r}")
        if not self.merge_growth > 1:
            raise ValueError(f"merge_growth must be a ratio > 1, got {self.merge_growth!r}")
        for name in ("reidentify", "reidentify_motion", "absorb_pieces", "inherit_target", "reacquire", "share_pieces",
                     "continue_pieces", "join_pieces"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")

    @classmethod
    def from_mapping(cls, mapping: dict[str, Any]) -> TrackingParams:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise ValueError(f"unknown tracking parameters {unknown}; known: {sorted(known)}")
        return cls(**mapping)

    @property
    def diagonal(self) -> float:
        return math.hypot(self.width, self.height)


class _Appearance:
    __slots__ = ("area", "bbox", "centroid", "shape", "timestamp")

    def __init__(self, observation: Observation, shape: ShapeMask, timestamp: int) -> None:
        self.area = observation.area
        self.bbox = np.asarray(observation.bbox, dtype=np.float64)
        self.centroid = np.asarray(observation.centroid_m, dtype=np.float64)
        self.shape = shape
        self.timestamp = timestamp


class _Object:
    __slots__ = ("_boxes", "_centroids", "_times", "apart", "appearances", "beside", "first_seen", "id", "last_seen",
                 "moved", "origin", "seen")

    def __init__(self, object_id: int, history: int, timestamp: int) -> None:
        self.id = object_id
        self.beside: dict[int, int] = {}  # other object id → device ticks both were seen side by side
        self.apart = False  # seen beside the target (not inside its box) while the target was whole
        self.appearances: deque[_Appearance] = deque(maxlen=history)
        self.first_seen = self.last_seen = timestamp
        self.seen = 0
        self.origin: np.ndarray | None = None  # the first appearance's centroid
        self.moved = False  # an appearance was ever more than STILL_M from it
        # the kept appearances' boxes, 3-D centroids and device times as arrays, oldest first (every
        # frame compares each cluster with all of them): rows [0, len(appearances))
        self._boxes = np.empty((history, 4))
        self._centroids = np.empty((history, 3))
        self._times = np.empty(history, np.int64)

    def add(self, appearance: _Appearance) -> None:
        if self.appearances and float(np.linalg.norm(appearance.centroid - self.appearances[-1].centroid)) > MOVED_ON_M:
            self.apart = False  # the track moved on to another thing: what was seen of the old one is void
        if self.origin is None:
            self.origin = appearance.centroid
        elif not self.moved and float(np.linalg.norm(appearance.centroid - self.origin)) > STILL_M:
            self.moved = True
        n = len(self.appearances)
        if n == self.appearances.maxlen:  # the oldest goes, as from the deque
            n -= 1
            self._boxes[:n] = self._boxes[1:]
            self._centroids[:n] = self._centroids[1:]
            self._times[:n] = self._times[1:]
        self._boxes[n] = appearance.bbox
        self._centroids[n] = appearance.centroid
        self._times[n] = appearance.timestamp
        self.appearances.append(appearance)
        self.last_seen = appearance.timestamp
        self.seen += 1

    def table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The kept appearances' boxes (N×4), 3-D centroids (N×3) and device times (N), oldest first."""
        n = len(self.appearances)
        return self._boxes[:n], self._centroids[:n], self._times[:n]

    def still(self) -> bool:
        """Seen for at least ``STILL_S`` (first to last) and never moved (``STILL_M``): a crate, a wall."""
        return not self.moved and self.last_seen - self.first_seen >= STILL_S * TICKS_PER_S

    def hold(self, timestamp: int) -> None:
        """Seen inside a merged cluster: kept alive, its appearances untouched."""
        self.last_seen = max(self.last_seen, timestamp)

    def velocity(self) -> np.ndarray | None:
        """The 3-D centroid's velocity, m/s: the least-squares line through the appearances of the
        last ``MOTION_S`` before the newest; None when they span less than ``MOTION_MIN_S`` or
        number fewer than 4."""
        if len(self.appearances) < 4:
            return None
        newest = self.appearances[-1].timestamp
        recent = [a for a in self.appearances if newest - a.timestamp <= MOTION_S * TICKS_PER_S]
        t = np.array([(a.timestamp - newest) / TICKS_PER_S for a in recent])
        if len(recent) < 4 or -t[0] < MOTION_MIN_S:
            return None
        y = np.array([a.centroid for a in recent])
        t = t - t.mean()
        slope = (t @ (y - y.mean(axis=0))) / float(t @ t)
        speed = float(np.linalg.norm(slope))
        return slope * (MOTION_MAX_MPS / speed) if speed > MOTION_MAX_MPS else slope


@dataclass(frozen=True, slots=True)
class FrameTracks:
    """The outcome of one frame: ``ids[i]`` is the track of observation i."""

    timestamp: int
    observations: list[Observation]
    ids: list[int]
    target: int | None
    target_position: tuple[float, float, float] | None
    tracks: list[dict[str, Any]]


class Tracker:
    """The stateful tracker: call :meth:`update` with each frame's clusters, in frame order."""

    def __init__(self, params: TrackingParams | None = None) -> None:
        self.params = params or TrackingParams()
        self._objects: dict[int, _Object] = {}
        self._departed: dict[int, tuple[_Object, int]] = {}  # objects that walked out: id → (object, side)
        self._departed_target: int | None = None  # the target, if it walked out and may come back
        self._next_id = 1
        self._now: int | None = None
        self.target: int | None = None
        self._last: FrameTracks | None = None
        self.reidentified = 0  # new objects folded into older ones
        self.absorbed = 0  # pieces that ended in the whole they were part of
        self.joined = 0  # objects folded into another they were seen touching
        self.held = 0  # clusters taken for merges of several objects
        self.inherited = 0  # times the target moved on to a larger cluster covering it
        self._selected_at: int | None = None  # device time of the last selection
        self.reacquired = 0  # times the target moved to another track that fits its model
        self._views: deque[_Appearance] = deque(maxlen=self.params.reacquire_views)  # the target's model
        self._view_shape: tuple[float, np.ndarray] | None = None  # its size and box sizes, until it changes
        self._frame_at: int | None = None  # device time of the previous frame
        self._pieces: list[tuple[Any, float, int]] = []  # the previous frame's clusters: box, depth, id
        self._view_at: int | None = None  # device time of the newest view in it

    # --- matching ----------------------------------------------------------------------------------
    def update(self, observations: Sequence[Observation], timestamp: int) -> FrameTracks:
        """Match one frame's clusters to the objects; returns their track ids and the target.

        ``timestamp`` is the frame's device time in 60 MHz ticks (unwrapped). A timestamp more than
        ``forget_s`` older than the last one (a replay that started over) clears every object.
        """
        p = self.params
        timestamp = int(timestamp)
        if self._now is not None and timestamp < self._now - p.forget_s * TICKS_PER_S:
            log.warning("device time went back by %.1f s: forgetting every object", (self._now - timestamp) / TICKS_PER_S)
            self._objects.clear()
            self._departed.clear()
            self.target = self._departed_target = None
        self._now = timestamp if self._now is None else max(self._now, timestamp)
        self._forget(timestamp)
        shapes = [ShapeMask(o.mask) for o in observations]
        owners = self._match(observations, shapes, timestamp)
        largest = _largest(observations, owners)  # each object's largest cluster: the appearance it keeps
        ids: list[int] = []
        for i, (obs, shape, owner) in enumerate(zip(observations, shapes, owners)):
            obj = self._objects.get(owner) if owner is not None else None
            if obj is not None and largest[owner] != i:
                obj.hold(timestamp)  # a smaller piece of the object: its id, not its history
                ids.append(obj.id)
                continue
            if obj is not None and self._merged(obj, obs, timestamp):
                obj.hold(timestamp)
                ids.append(obj.id)
                self.held += 1
                continue
            if obj is None:
                obj = _Object(self._next_id, p.history, timestamp)
                self._objects[obj.id] = obj
                self._next_id += 1
            obj.add(_Appearance(obs, shape, timestamp))
            ids.append(obj.id)
        previous, self._frame_at = self._frame_at, timestamp
        if p.reidentify:
            self._count_beside(observations, ids, previous, timestamp)
            ids = self._reidentify(list(observations), shapes, ids, timestamp)
        if p.absorb_pieces and previous is not None:
            ids = self._absorb(observations, ids, previous)
        if p.join_pieces and len(ids) > 1:
            ids = self._join(observations, ids, timestamp)
        if p.inherit_target and self.target is not None and self._selected_at is not None \
                and timestamp - self._selected_at <= p.inherit_s * TICKS_PER_S:
            self._inherit_target(observations, ids, timestamp)
        if p.reacquire and self.target is not None:
            self._reacquire(observations, shapes, ids, timestamp)
        return self._publish(list(observations), ids, timestamp)

    def _forget(self, now: int) -> None:
        """Forget objects unseen for too long; those that walked out at a side border depart instead
        (see ``reenter_s``)."""
        p = self.params
        horizon = now - p.forget_s * TICKS_PER_S
        tentative = now - p.tentative_forget_s * TICKS_PER_S
        for object_id in [i for i, o in self._objects.items()
                          if o.last_seen < horizon or (o.seen < p.tentative_seen and o.last_seen < tentative)]:
            obj = self._objects.pop(object_id)
            side = _side(obj.appearances[-1].bbox, p) if obj.appearances and obj.seen >= p.tentative_seen else 0
            if self.target == object_id:
                log.info("target track %d forgotten", object_id)
                self.target = None
                self._departed_target = object_id
            if p.reenter_s is not None and side:
                self._depart(obj, side)
            elif self._departed_target == object_id:
                self._departed_target = None
        if self._departed:
            gone = now - (p.reenter_s or 0.0) * TICKS_PER_S
            for object_id in [i for i, (o, _side_) in self._departed.items() if o.last_seen < gone]:
                del self._departed[object_id]
                if self._departed_target == object_id:
                    self._departed_target = None

    def _depart(self, obj: _Object, side: int) -> None:
        """``obj`` walked out at ``side``. Objects that walked out there within
        ``tentative_forget_s`` of it at its depth (within ``MOVED_ON_M``) were pieces of one person
        leaving: only the one seen most often waits for them to come back."""
        p = self.params
        last = obj.appearances[-1]
        for other_id, (other, out) in list(self._departed.items()):
            if out == side and abs(other.last_seen - obj.last_seen) <= p.tentative_forget_s * TICKS_PER_S \
                    and abs(other.appearances[-1].centroid[2] - last.centroid[2]) <= MOVED_ON_M:
                if other.seen >= obj.seen:
                    if self._departed_target == obj.id:
                        self._departed_target = other.id
                    return
                del self._departed[other_id]
                if self._departed_target == other_id:
                    self._departed_target = obj.id
        self._departed[obj.id] = (obj, side)

    def _candidates(self, boxes: np.ndarray, centroids: np.ndarray, now: int, objects: Sequence[_Object]) \
            -> tuple[list[_Appearance], np.ndarray, np.ndarray, np.ndarray]:
        """Every kept appearance of ``objects``: (appearances, owner ids, age weights, d_bbox N×M).

        Pairs outside the 3-D gate get an infinite d_bbox.
        """
        p = self.params
        apps = [a for o in objects for a in o.appearances]
        if not apps:
            return apps, np.zeros(0, np.int64), np.zeros(0), np.zeros((len(boxes), 0))
        tables = [o.table() for o in objects]
        counts = [len(t[2]) for t in tables]
        owner = np.repeat(np.array([o.id for o in objects], dtype=np.int64), counts)
        ages = np.maximum((now - np.concatenate([t[2] for t in tables])) / TICKS_PER_S, 0.0)
        weight = 1.0 + ages / p.tau_s
        # per corner coordinate, clusters × appearances (a sum over a short last axis is slow in numpy)
        corners = np.concatenate([t[0] for t in tables]).T
        d_bbox = np.abs(boxes[:, :1] - corners[0])
        for k in (1, 2, 3):
            d_bbox += np.abs(boxes[:, k:k + 1] - corners[k])
        d_bbox /= p.diagonal
        if p.gate_m is not None or p.position_weight:
            where = np.concatenate([t[1] for t in tables]).T
            apart = np.square(centroids[:, :1] - where[0])
            for k in (1, 2):
                apart += np.square(centroids[:, k:k + 1] - where[k])
            np.sqrt(apart, out=apart)
            if p.position_weight:
                d_bbox += p.position_weight * apart
            if p.gate_m is not None:
                # a thing seen still stays where it was: its gate grows (slowly) from when it was last seen
                still = [(now - o.last_seen) / TICKS_PER_S * STILL_MPS if o.still() else -1.0 for o in objects]
                allowance = np.repeat(np.array(still, dtype=np.float64), counts)
                allowance = np.where(allowance >= 0.0, allowance, p.gate_mps * ages)
                d_bbox[apart > p.gate_m + allowance] = np.inf
        d_bbox *= weight
        return apps, owner, weight, d_bbox

    def _match(self, observations: Sequence[Observation], shapes: list[ShapeMask], now: int) -> list[int | None]:
        """Each cluster's object (None: a new one). With ``share_pieces``, pieces of one thing may
        share an object (see :class:`TrackingParams`)."""
        n = len(observations)
        if n == 0 or not self._objects:
            return [None] * n
        boxes = np.array([o.bbox for o in observations], dtype=np.float64)
        centroids = np.array([o.centroid_m for o in observations], dtype=np.float64)
        apps, owner, weight, d_bbox = self._candidates(boxes, centroids, now, list(self._objects.values()))
        order = np.argsort(d_bbox, axis=1, kind="stable")
        threshold = self.params.match_threshold
        cache: dict[tuple[int, int], float] = {}

        def best(i: int, taken: set[int]) -> tuple[int | None, float]:
            best_id, best_d = None, threshold
            row = d_bbox[i]
            for m in order[i].tolist():
                rough = row[m]
                if rough >= best_d:  # early stop: every later appearance has a larger d_bbox
                    break
                object_id = int(owner[m])
                if object_id in taken:
                    continue
                d = cache.get((i, m))
                if d is None:
                    d = rough + weight[m] * shapes[i].d22(apps[m].shape) / MASK_SIZE
                    cache[(i, m)] = d
                if d < best_d:
                    best_id, best_d = object_id, d
            return best_id, best_d

        taken: set[int] = set()
        result: list[int | None] = [None] * n
        choice = [best(i, taken) for i in range(n)]
        share = self.params.share_pieces
        pieces = _stacked(observations, SHARE_ACROSS) | _split(observations) if share else np.zeros((n, n), dtype=bool)
        open_ = set(range(n))
        while True:
            pending = [i for i in open_ if choice[i][0] is not None]
            if not pending:
                break
            i = min(pending, key=lambda j: choice[j][1])
            object_id = choice[i][0]
            if share:
                # of the clusters wanting it that overlap (RIVAL_OVERLAP) at its depth, the largest
                # takes it: a person's upper part, not the leg piece beside it that fits a little better
                z, box = observations[i].centroid_m[2], observations[i].bbox
                rivals = [i] + [j for j in pending if j != i and choice[j][0] == object_id
                                and abs(observations[j].centroid_m[2] - z) <= STACKED_M
                                and _common_area(observations[j].bbox, box)
                                >= RIVAL_OVERLAP * min(_box_area(observations[j].bbox), _box_area(box))]
                i = max(rivals, key=lambda j: observations[j].area)
            result[i] = object_id
            taken.add(object_id)
            open_.discard(i)
            holders = [k for k in range(n) if result[k] == object_id]
            for j in list(open_):
                if choice[j][0] == object_id:
                    if any(pieces[j, k] for k in holders):
                        result[j] = object_id  # another piece of the same thing: it shares the object
                        open_.discard(j)
                        holders.append(j)
                    else:
                        choice[j] = best(j, taken)
        if share:
            # an unmatched piece coming in at a side border with a matched one (above or below it,
            # at its depth): the two are one thing entering the image
            matched = [k for k in range(n) if result[k] is not None]
            for j in range(n):
                if result[j] is None and _side(observations[j].bbox, self.params):
                    z = observations[j].centroid_m[2]
                    k = next((k for k in matched if pieces[j, k] and _side(observations[k].bbox, self.params)
                              and abs(observations[k].centroid_m[2] - z) <= ENTERING_DEPTH_SHARE * z), None)
                    if k is not None:
                        result[j] = result[k]
        if self.params.continue_pieces:
            self._continue_pieces(observations, result)
        if share:
            _enclosed_share(observations, result, self._boxes_before())
            _behind_share(observations, result)
        return result

    def _continue_pieces(self, observations: Sequence[Observation], result: list[int | None]) -> None:
        """A part coming off: an unmatched cluster lying mostly (``ABSORB_SHARE``) inside an
        object's box of the previous frame — the box around its clusters at this one's depth (within
        ``STACKED_M``) — is a piece of that object and takes it (of several, the one it lies most
        inside), if it lies above or below the object's other clusters in this frame (overlapping
        them by at most ``CONTINUE_OVERLAP`` of the shorter one's height), not beside them. Smaller
        pieces keep no appearance to be matched by, and a piece that broke off a whole matches the
        whole's appearances badly."""
        if not self._pieces or None not in result:
            return
        stacked = _stacked(observations, SHARE_ACROSS, math.inf, CONTINUE_OVERLAP)
        for j, obs in enumerate(observations):
            if result[j] is not None:
                continue
            # each object's box in the previous frame, around its clusters at this one's depth
            boxes: dict[int, list[float]] = {}
            for box, z, object_id in self._pieces:
                if object_id in self._objects and abs(z - obs.centroid_m[2]) <= STACKED_M:
                    b = boxes.setdefault(object_id, list(box))
                    b[:] = [min(b[0], box[0]), min(b[1], box[1]), max(b[2], box[2]), max(b[3], box[3])]
            fits = [(_share_inside(obs.bbox, box), object_id) for object_id, box in boxes.items()]
            # not beside the object's clusters of this frame (two people who stood as one and part)
            fits = [f for f in fits if f[0] >= ABSORB_SHARE
                    and all(stacked[j, k] for k, owner in enumerate(result) if owner == f[1])]
            if fits:
                result[j] = max(fits)[1]

    def _merged(self, obj: _Object, obs: Observation, now: int) -> bool:
        """Whether ``obs``, matched to ``obj``, looks like ``obj`` run together with something else:
        its area grew past ``merge_growth`` times the median of the kept appearances' areas, and the
        last kept appearance is at most ``merge_hold_s`` old (a lasting growth is accepted)."""
        p = self.params
        if p.merge_hold_s is None or not obj.appearances:
            return False
        last = obj.appearances[-1]
        if now - last.timestamp > p.merge_hold_s * TICKS_PER_S:
            return False
        if _at_border(obs.bbox, p) or _at_border(last.bbox, p):
            return False  # entering or leaving the image: growing is normal there
        return obs.area > p.merge_growth * float(np.median([a.area for a in obj.appearances]))

    def _inherit_target(self, observations: Sequence[Observation], ids: list[int], now: int) -> None:
        """Follow the whole when the target is a part: when one cluster of another track covers
        ≥ 60 % of the target's box at its depth (depths within the 3-D gate's radius) and is larger than it — larger
        than its last appearance when the target went unseen in this frame, at least twice its area
        when the target was seen — the target becomes that cluster's track (a fragment the user
        picked, grown into, or lying on, the whole person). Clusters whose box is more than
        ``INHERIT_MAX_GROWTH`` times the target's, or covers more than ``INHERIT_MAX_SHARE`` of the
        image, do not count."""
        p = self.params
        obj = self._objects.get(self.target) if self.target is not None else None
        if obj is None or not obj.appearances:
            return
        last = obj.appearances[-1]
        seen = self.target in ids
        area = max(_box_area(last.bbox), 1.0)
        age = (now - last.timestamp) / TICKS_PER_S
        reach = INHERIT_DEPTH_M + p.gate_mps * age
        needed = 2.0 * last.area if seen else last.area
        best, best_cover = None, 0.6
        for obs, object_id in zip(observations, ids):
            if object_id == self.target:
                continue
            cover = _common_area(last.bbox, obs.bbox) / area
            box_area = _box_area(obs.bbox)
            if box_area > INHERIT_MAX_GROWTH * area or box_area > INHERIT_MAX_SHARE * p.width * p.height:
                continue  # a wall or the floor behind the target, not the rest of it
            if cover >= best_cover and obs.area >= needed and abs(obs.centroid_m[2] - last.centroid[2]) <= reach:
                best, best_cover = object_id, cover
        if best is not None:
            log.debug("target %d continues as track %d", self.target, best)
            self.target = best
            self.inherited += 1
            self._new_target()  # the selection was a part: the model is the whole's

    def _reacquire(self, observations: Sequence[Observation], shapes: list[ShapeMask], ids: list[int],
                   now: int) -> None:
        """Keep the target's model up to date from its own cluster; when that cluster does not fit the
        model (or the target went unseen), hand the target to the track whose cluster fits it best
        near where the target was last seen whole (see :class:`TrackingParams`)."""
        p = self.params
        views = self._views
        own = _largest(observations, ids).get(self.target) if self.target is not None else None
        if not views:
            obj = self._objects.get(self.target) if self.target is not None else None
            if obj is not None:  # a selection: the model starts from the track's own whole views
                views.extend(a for a in obj.appearances if not _at_border(a.bbox, p))
                self._view_shape = None
                self._view_at = views[-1].timestamp if views else None
            if not views:  # none yet (the target is entering the image): nothing to reacquire with
                return
        own_score = self._fit(observations[own], shapes[own]) if own is not None else math.inf
        if own_score < p.reacquire_threshold:
            self._add_view(observations[own], shapes[own], now)
            # what is seen beside the target, not as a part of it, is something else for good
            self._mark_apart(observations[own], observations, ids)
            return
        assert self._view_at is not None
        reach = min(p.reacquire_m + p.reacquire_mps * max(now - self._view_at, 0) / TICKS_PER_S, p.reacquire_max_m)
        anchor = views[-1].centroid
        best, best_score = None, min(p.reacquire_threshold, own_score)
        for i, (obs, object_id) in enumerate(zip(observations, ids)):
            if object_id == self.target or self._objects[object_id].apart or math.dist(obs.centroid_m, anchor) > reach:
                continue
            score = self._fit(obs, shapes[i])
            if score < best_score:
                best, best_score = i, score
        if best is not None:
            log.debug("target %d reacquired as track %d (fit %.2f)", self.target, ids[best], best_score)
            self.target = ids[best]
            self.reacquired += 1
            self._add_view(observations[best], shapes[best], now)
        elif own is not None and not _at_border(observations[own].bbox, p) \
                and math.dist(observations[own].centroid_m, anchor) <= reach:
            self._add_view(observations[own], shapes[own], now, fitted=False)

    def _model_size(self) -> float:
        """The target's size in the model: the 90th percentile of its views' area × depth² (pixels
        at 1 m: a person's size whatever their distance)."""
        return self._model()[0]

    def _model(self) -> tuple[float, np.ndarray]:
        """The model's size (:meth:`_model_size`) and its views' box widths and heights (N×2),
        computed again only after the views changed."""
        if self._view_shape is None:
            views = self._views
            size = _percentile([float(v.area * v.centroid[2] ** 2) for v in views], 90)
            boxes = np.array([v.bbox for v in views], dtype=np.float64).reshape(-1, 4)
            self._view_shape = size, np.stack([boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]], axis=1)
        return self._view_shape

    def _fit(self, obs: Observation, shape: ShapeMask) -> float:
        """How well a cluster fits the target's model: the least d_bbox (the boxes centred on each
        other) + d22/32 over its views,
        d22 computed only where d_bbox alone can still beat the best; infinite for a cluster less
        than half the target's size (a piece of it, however well its box fits) or more than twice it
        (a wall)."""
        p = self.params
        size = obs.area * obs.centroid_m[2] ** 2
        model, sides = self._model()
        if not 0.5 * model <= size <= 2.0 * model:
            return math.inf
        # boxes compared centred on each other: the target may have moved while out of sight, and
        # where it may be is the reach's business; what must match is its size and shape
        x0, y0, x1, y1 = (float(c) for c in obs.bbox)
        rough = np.abs(sides[:, 0] - (x1 - x0))
        rough += np.abs(sides[:, 1] - (y1 - y0))
        rough *= 2.0
        rough /= p.diagonal
        best = math.inf
        for m in np.argsort(rough, kind="stable").tolist():
            if rough[m] >= best:
                break
            best = min(best, float(rough[m]) + shape.d22(self._views[m].shape) / MASK_SIZE)
        return best

    def _add_view(self, obs: Observation, shape: ShapeMask, now: int, fitted: bool = True) -> None:
        """A whole view (clear of the border, at least half the target's size) joins the model.
        An unfitted one (the target's own cluster, changed beyond the model) only when no other fits."""
        p = self.params
        if _at_border(obs.bbox, p):
            return
        if self._views and obs.area * obs.centroid_m[2] ** 2 < 0.5 * self._model_size():
            return
        if not fitted and self._view_at is not None and now - self._view_at < TICKS_PER_S // 2:
            return  # a shape change is taken in at most twice a second, so a passing fragment cannot take over
        self._views.append(_Appearance(obs, shape, now))
        self._view_shape = None
        self._view_at = now

    def _count_beside(self, observations: Sequence[Observation], ids: list[int], last: int | None, now: int) -> None:
        """Add this frame's duration to every pair of objects seen together in it, except pieces of
        one thing: boxes sharing at least half the narrower one's width at depths within
        ``STACKED_M``, however much they overlap down — a head above a body, legs below a torso an
        occluder cut off, a trailing leg behind the body (two people that close would stand in each
        other) — and a box lying mostly inside the other at about its depth (:func:`_enclosed`)."""
        if last is None or len(ids) < 2:
            return
        step = min(max(now - last, 0), TICKS_PER_S // 10)
        beside = ~_stacked(observations, overlap_share=math.inf)
        beside &= ~_enclosed(observations)
        for i, j in zip(*np.nonzero(np.triu(beside, 1))):
            a, b = self._objects[ids[i]], self._objects[ids[j]]
            if a is not b:
                a.beside[b.id] = a.beside.get(b.id, 0) + step
                b.beside[a.id] = b.beside.get(a.id, 0) + step

    def _reidentify(self, observations: list[Observation], shapes: list[ShapeMask], ids: list[int],
                    now: int) -> list[int]:
        """Fold new objects into older, unseen ones that match their cluster (see the module doc).

        Candidate pairs (a new object's cluster, an older object's kept appearance) within
        ``reidentify_m`` in 3-D are scored d_bbox + d22 without age weighting (the time since the
        older object was seen may be long: the radius stands in for it); the pairs below
        ``reidentify_threshold`` are taken greedily, those with an established older object (seen
        first more than ``reidentify_s`` ago) before those with a young one, each by increasing
        score, except that of several clusters fitting one older object at one depth the largest
        goes first (:func:`_whole_first`); each object once (but new objects stacked one above the
        other fold together).
        """
        p = self.params
        young_after = now - p.reidentify_s * TICKS_PER_S
        seen_now = set(ids)
        largest = _largest(observations, ids)  # pieces share an object: each object's largest cluster
        young = sorted(i for object_id, i in largest.items() if self._objects[object_id].first_seen >= young_after)
        if not young:
            return ids
        largest_now = {object_id: observations[i].area for object_id, i in largest.items()}
        velocities: dict[int, np.ndarray | None] = {}  # per object, fitted once a frame
        pairs: list[tuple[float, int, int]] = []
        # (pieces one above the other, for those coming in at a side border)
        stacked = _stacked(observations, overlap_share=math.inf) if any(_side(observations[i].bbox, p) for i in young) else None
        for i in young:
            newcomer = self._objects[ids[i]]
            # two objects seen side by side for longer than reidentify_overlap_s are two things (a
            # passer who walked into the target is not the target coming back); pieces of one, seen
            # stacked while an occluder cut it, are not
            overlap = p.reidentify_overlap_s * TICKS_PER_S
            # (an older object seen now only on a small piece counts too, if it was once about as
            # large as this cluster and seen at its depth: the piece is what is left of it beside
            # the whole it shows again; not for a cluster at the border, where a person walking in
            # past a crate matches the crate, nor for one 0.45 m behind a box the box's piece is left of)
            older = [o for o in self._objects.values()
                     if (o.id not in seen_now or (largest_now.get(o.id, 0) < ON_PIECE * observations[i].area
                                                  and _once_as_large(o, observations[i])
                                                  and not _at_border(observations[i].bbox, p)
                                                  and _seen_at_depth(o, observations[i].centroid_m[2])))
                     and o.first_seen < newcomer.first_seen and newcomer.beside.get(o.id, 0) <= overlap]
            side = _side(observations[i].bbox, p)
            if side and not any(
                    ids[k] != ids[i] and _side(observations[k].bbox, p) == side
                    and abs(observations[k].centroid_m[2] - observations[i].centroid_m[2]) <= MOVED_ON_M
                    and not (stacked is not None and stacked[i, k] and self._objects[ids[k]].first_seen >= young_after)
                    for k in range(len(observations))):
                # coming in alone at a side border (not a piece of someone there; new pieces one
                # above the other come in together): who walked out at that border may be back
                back = [o for o, out in self._departed.values() if out == side and o.first_seen < newcomer.first_seen]
                # and if only one walked out there at about this depth (forgotten or not), it is
                # that one, whatever its first sliver looks like (an arm fits no whole view)
                out_there = back + [o for o in older if o.id not in seen_now and o.seen >= p.tentative_seen
                                    and o.appearances and _side(o.appearances[-1].bbox, p) == side]
                older += back
                z = observations[i].centroid_m[2]
                at_depth = [o for o in out_there if abs(o.appearances[-1].centroid[2] - z) <= MOVED_ON_M]
                if len(at_depth) == 1:
                    pairs.append((math.nextafter(p.reidentify_threshold, 0.0), i, at_depth[0].id))  # any true fit wins
            apps = [a for o in older for a in o.appearances]
            if not apps:
                continue
            owner = [o.id for o in older for _ in o.appearances]
            where = np.concatenate([a.centroid for a in apps]).reshape(-1, 3)
            centre = np.asarray(observations[i].centroid_m)
            box = np.asarray(observations[i].bbox, dtype=np.float64)
            seen_boxes = np.array([a.bbox for a in apps])
            ages = np.array([max(now - a.timestamp, 0) for a in apps]) / TICKS_PER_S
            # a cluster within an appearance's rows may be a piece of what it showed whole (legs
            # below an occluder): its height in it says nothing of where that thing is
            level = (box[1] >= seen_boxes[:, 1] - SPLIT_SLACK_PX) & (box[3] <= seen_boxes[:, 3] + SPLIT_SLACK_PX)
            offset = where - centre
            offset[level, 1] = 0.0
            # walked behind something: an established object unseen for HIDDEN_S, seen last at this
            # cluster's depth across a nearer cluster from it and no farther than it could have
            # walked since, is compared as if it stood here (an occluder hides all of the way)
            hidden = {o.id for o in older if o.id not in seen_now and o.first_seen < young_after
                      and now - o.last_seen >= HIDDEN_S * TICKS_PER_S}
            behind = np.array([k in hidden for k in owner])
            if behind.any():
                behind &= (np.abs(offset[:, 2]) <= REIDENTIFY_DEPTH_M) \
                    & (np.abs(offset[:, 0]) <= p.reidentify_m + MOTION_MAX_MPS * ages)
                behind &= _hidden_between(seen_boxes, where[:, 2], box, centre[2], observations)
                offset[behind, 0] = 0.0
            apart = np.linalg.norm(offset, axis=1)
            near = apart <= p.reidentify_m
            deep = np.abs(where[:, 2] - centre[2])  # depth differences, metres
            if p.reidentify_motion:
                # or near where the appearance would be now, had its object kept going
                for o in older:
                    if o.id not in velocities:
                        velocities[o.id] = o.velocity()
                lead = np.minimum(ages, MOTION_HORIZON_S)
                v_m = np.array([velocities[k] if velocities[k] is not None else (0.0, 0.0, 0.0) for k in owner])
                v_m[:, 1] = 0.0  # people walk: a vertical drift is their visible part changing (occluded)
                ahead = where + v_m * lead[:, None] - centre
                ahead[level, 1] = 0.0
                near |= np.linalg.norm(ahead, axis=1) <= p.reidentify_m
                ahead += centre
                deep = np.minimum(deep, np.abs(ahead[:, 2] - centre[2]))
            near &= deep <= REIDENTIFY_DEPTH_M
            term = p.reidentify_depth_weight * deep
            best: dict[int, float] = {}
            for m in np.flatnonzero(near).tolist():
                seen_box = seen_boxes[m]
                rough = float(np.abs(seen_box - box).sum())
                if behind[m]:  # (or centred on this cluster: where it would be now)
                    shift = ((box[0] + box[2]) - (seen_box[0] + seen_box[2])) / 2
                    rough = min(rough, float(np.abs(seen_box + shift * _ACROSS - box).sum()))
                rough = rough / p.diagonal + float(term[m])
                if rough >= min(best.get(owner[m], p.reidentify_threshold), p.reidentify_threshold):
                    continue
                d = rough + shapes[i].d22(apps[m].shape) / MASK_SIZE
                if d < best.get(owner[m], p.reidentify_threshold):
                    best[owner[m]] = d
            pairs += [(d, i, old_id) for old_id, d in best.items()]
        done_obs: set[int] = set()
        done_old: dict[int, list[int]] = {}  # old object → the clusters folded into it
        stacked = _stacked(observations, SHARE_ACROSS) if len(pairs) > 1 else None
        # an established object before a young one, however much better the young one fits: a young
        # object is mostly a fragment (the first piece of someone coming out from behind another),
        # and what comes out whole is who it was a fragment of
        first = {k: o.first_seen for k, o in self._objects.items()} | {k: o.first_seen for k, (o, _s) in self._departed.items()} \
            if pairs else {}
        order = _whole_first(sorted((first[old_id] >= young_after, d, i, old_id) for d, i, old_id in pairs), observations)
        for _young, _d, i, old_id in order:
            if i in done_obs or ids[i] == old_id or (old_id not in self._objects and old_id not in self._departed):
                continue  # (an old object that was itself young and has been folded into another)
            if old_id in done_old and (stacked is None or not any(stacked[i, k] for k in done_old[old_id])):
                continue  # (another piece of the same thing, stacked on one folded into it, folds too)
            if p.reacquire and old_id == self.target and not self._views:
                continue  # nothing folds into the target's track before the target was once seen whole
            young_id = ids[i]
            if old_id in self._departed:  # back in at the border it walked out at
                self._objects[old_id] = self._departed.pop(old_id)[0]
                if self._departed_target == old_id:
                    self._departed_target = None
                    if self.target is None:
                        self.target = old_id
                        log.info("target track %d came back", old_id)
            self._fold(self._objects[young_id], self._objects[old_id])
            ids = [old_id if object_id == young_id else object_id for object_id in ids]
            done_obs.add(i)
            done_old.setdefault(old_id, []).append(i)
        return ids

    def _absorb(self, observations: Sequence[Observation], ids: list[int], previous: int) -> list[int]:
        """Pieces joined again: objects seen in the previous frame, unseen in this one, whose last box
        lies mostly (``ABSORB_SHARE``) inside a cluster's box at its depth (``STACKED_M``), and that
        were never seen beside that cluster's object for longer than ``reidentify_overlap_s``, were
        pieces of the thing that cluster shows whole again. They are one identity: the oldest of them
        (and the cluster's own object) keeps its id, and the cluster takes it; the others end."""
        p = self.params
        seen_now = set(ids)
        overlap = p.reidentify_overlap_s * TICKS_PER_S
        gone = [o for o in self._objects.values() if o.id not in seen_now and o.last_seen == previous and o.appearances]
        if not gone:
            return ids
        for i, obs in enumerate(observations):
            own = self._objects.get(ids[i])
            if own is None:
                continue
            pieces = []
            for o in gone:
                if o.id not in self._objects:
                    continue
                last = o.appearances[-1]
                if _share_inside(last.bbox, obs.bbox) >= ABSORB_SHARE \
                        and abs(last.centroid[2] - obs.centroid_m[2]) <= STACKED_M \
                        and own.beside.get(o.id, 0) <= overlap and not (o.apart and own.id == self.target):
                    pieces.append(o)
            if not pieces:
                continue
            keeper = min([own, *pieces], key=lambda o: o.first_seen)
            for o in [own, *pieces]:
                if o is keeper:
                    continue
                if o is own:
                    self._fold(own, keeper)  # the cluster's object was the newer piece: the keeper goes on
                else:
                    self._drop(o, keeper)
            ids = [keeper.id if object_id == own.id else object_id for object_id in ids]
            self.absorbed += len(pieces)
        return ids

    def _join(self, observations: Sequence[Observation], ids: list[int], now: int) -> list[int]:
        """Pieces seen touching join: two objects whose clusters touch one above the other
        (:func:`_touching`) at one depth, and that were never seen beside each other for longer than
        ``reidentify_overlap_s``, are pieces of one thing — the younger is folded into the older,
        which keeps its id. (A torso and legs an occluder's edge cut apart, each matched to an object
        of its own since; left alone, the person's id would change whenever the other piece becomes
        the larger.) Pieces a nearer cluster bridges (:func:`_bridged`) join the same way once the
        older is established, and so do the two sides of a passer (:func:`_split`) when the younger
        was first seen inside the older one's box of the frame before (``SPLIT_BORN_INSIDE``). Pieces
        stacked however much they overlap (``ALIGNED_ACROSS``) join when the younger has just come
        into view while the older was out of it (``ALIGNED_NEW_S``): the two halves of someone coming
        out from behind another person, the older track on one of them."""
        overlap = self.params.reidentify_overlap_s * TICKS_PER_S
        touching = _touching(observations)
        bridged = _bridged(observations)
        split = _split(observations)
        aligned = _stacked(observations, ALIGNED_ACROSS, STACKED_M, math.inf)
        pieces = touching | bridged | split | aligned
        established = self.params.reidentify_s * TICKS_PER_S
        boxes_before = self._boxes_before() if split.any() else {}
        for i, j in zip(*np.nonzero(np.triu(pieces, 1))):  # (the matrices are symmetric)
            a, b = self._objects.get(ids[i]), self._objects.get(ids[j])
            if a is None or b is None or a is b or a.beside.get(b.id, 0) > overlap:
                continue
            old, young = (a, b) if a.first_seen <= b.first_seen else (b, a)
            if not (touching[i, j] or bridged[i, j] or split[i, j]):  # only aligned
                if now - young.first_seen > ALIGNED_NEW_S * TICKS_PER_S \
                        or any(view.timestamp == young.first_seen for view in old.appearances):
                    continue  # the younger is no new half, or the older was in view when it appeared
            elif not touching[i, j] and now - old.first_seen < established:
                continue  # bridged pieces of a thing just come into view: the whole may be an older track's
            elif not (touching[i, j] or bridged[i, j]) and not _born_inside(young, boxes_before.get(old.id), now - established):
                continue  # the two sides of a passer: a new piece must have come out of the older one's box
            self._fold(young, old)
            self.joined += 1
            ids = [old.id if k == young.id else k for k in ids]
        return ids

    def _boxes_before(self) -> dict[int, Any]:
        """Each track's box in the previous frame."""
        return {t["id"]: t["bbox"] for t in self._last.tracks} if self._last is not None else {}

    def _drop(self, piece: _Object, keeper: _Object) -> None:
        """``piece`` was a part of ``keeper``: it ends, what it was is the keeper's."""
        del self._objects[piece.id]
        for other in self._objects.values():
            other.beside.pop(piece.id, None)
        if self.target == piece.id:
            self.target = keeper.id
        log.debug("track %d absorbed into %d", piece.id, keeper.id)

    def _fold(self, young: _Object, old: _Object) -> None:
        seen, last_seen = old.seen, old.last_seen
        for appearance in young.appearances:
            old.add(appearance)  # (a jump voids what was seen beside the old one, as in matching)
        old.seen, old.last_seen = seen, last_seen
        for other_id, ticks in young.beside.items():
            other = self._objects.get(other_id)
            if other is not None and other is not old:
                old.beside[other_id] = old.beside.get(other_id, 0) + ticks
                other.beside[old.id] = other.beside.get(old.id, 0) + other.beside.pop(young.id, 0)
        old.seen += young.seen
        old.last_seen = max(old.last_seen, young.last_seen)
        del self._objects[young.id]
        if self.target == young.id:
            self.target = old.id
        self.reidentified += 1
        log.debug("track %d re-identified as %d", young.id, old.id)

    # --- output ------------------------------------------------------------------------------------
    def _publish(self, observations: list[Observation], ids: list[int], now: int) -> FrameTracks:
        """One track per object: the box around its clusters (pieces of one thing share it) and the
        mean of their points (their centroids weighted by area)."""
        tracks = []
        position = None
        for object_id in dict.fromkeys(ids):
            obj = self._objects[object_id]
            mine = [o for o, i in zip(observations, ids) if i == object_id]
            box = [min(o.bbox[0] for o in mine), min(o.bbox[1] for o in mine),
                   max(o.bbox[2] for o in mine), max(o.bbox[3] for o in mine)]
            if len(mine) == 1:
                where = tuple(mine[0].centroid_m)
            else:
                weights = np.array([max(o.area, 1) for o in mine], dtype=np.float64)
                where = tuple(float(c) for c in np.average([o.centroid_m for o in mine], axis=0, weights=weights))
            tracks.append({"id": object_id, "bbox": box, "position_m": list(where),
                           "age_s": round((now - obj.first_seen) / TICKS_PER_S, 3), "seen": obj.seen})
            if object_id == self.target:
                position = where
        self._pieces = [(o.bbox, o.centroid_m[2], i) for o, i in zip(observations, ids)]
        frame = FrameTracks(now, observations, ids, self.target, position, tracks)
        self._last = frame
        return frame

    def current(self) -> FrameTracks | None:
        """The last frame's outcome, with the target as selected now (a selection may have come since)."""
        frame = self._last
        if frame is not None and frame.target != self.target:
            # the track's published position: the mean over its pieces, as in :meth:`_publish`
            position = next((tuple(t["position_m"]) for t in frame.tracks if t["id"] == self.target), None)
            frame = self._last = replace(frame, target=self.target, target_position=position)
        return frame

    def target_json(self) -> dict[str, Any]:
        """``{"track": id or None, "position_m": [x, y, z] or None}`` for the last frame."""
        frame = self.current()
        position = None if frame is None else frame.target_position
        return {"track": self.target, "position_m": None if position is None else list(position)}

    # --- selection ---------------------------------------------------------------------------------
    def live_tracks(self) -> list[int]:
        return sorted(self._objects)

    def select_track(self, track: int) -> int:
        """Follow track ``track``; SelectionError if no live track has that id."""
        if isinstance(track, bool) or not isinstance(track, int) or track not in self._objects:
            raise SelectionError(f"no live track {track!r}", "track")
        self.target = track
        self._selected_at = self._now
        self._new_target()
        return track

    def select_pixel(self, u: float, v: float) -> int:
        """Follow the track of the last frame's cluster under pixel (u, v), else the nearest.

        Each cluster is scored by the distance from the pixel's centre (u + 0.5, v + 0.5) to its
        32×32 mask mapped back into its box (0 inside), plus ``SELECT_SIZE_PX`` per unit of the
        box's side (√area): a mask cell of a large cluster (a wall) spans many pixels and
        "contains" pixels that belong to a thin person in front of it or to the edge between a
        person's parts, so, at a similar distance, the smaller cluster wins.
        """
        frame = self._last
        if frame is None or not frame.observations:
            raise SelectionError("no clusters seen yet to select from", "pixel")
        scores = [_pixel_distance(obs, float(u) + 0.5, float(v) + 0.5)
                  + SELECT_SIZE_PX * math.sqrt((obs.bbox[2] - obs.bbox[0]) * (obs.bbox[3] - obs.bbox[1]))
                  for obs in frame.observations]
        self.target = frame.ids[int(np.argmin(scores))]
        self._selected_at = self._now
        self._new_target()
        return self.target

    def select_none(self) -> None:
        self.target = None
        self._new_target()

    def _new_target(self) -> None:
        """A selection: the target's model starts afresh, and what the last frame shows beside the
        target (outside its box) is something else."""
        self._views.clear()
        self._view_shape = None
        self._departed_target = None
        for obj in self._objects.values():
            obj.apart = False
        frame = self._last
        if frame is not None and self.target in frame.ids:
            own = _largest(frame.observations, frame.ids)[self.target]
            self._mark_apart(frame.observations[own], frame.observations, frame.ids)

    def _mark_apart(self, target: Observation, observations: Sequence[Observation], ids: Sequence[int]) -> None:
        """Every other track seen beside the target's cluster: its box mostly outside the target's
        and either clear of it or at another depth (a limb sticking out of the target's box at the
        target's depth is a part of it)."""
        for obs, object_id in zip(observations, ids):
            obj = self._objects.get(object_id)
            if object_id != self.target and obj is not None:
                inside = _common_area(target.bbox, obs.bbox)
                if inside < 0.5 * max(_box_area(obs.bbox), 1) \
                        and (inside == 0 or abs(obs.centroid_m[2] - target.centroid_m[2]) > STACKED_M):
                    obj.apart = True


def _percentile(values: Sequence[float], percent: float) -> float:
    """``np.percentile(values, percent)`` (linear, to the bit) for a short list: numpy's costs a
    tenth of a millisecond in calls alone, and the model's size is taken every frame."""
    ordered = sorted(values)
    n = len(ordered)
    position = (n - 1) * (percent / 100)
    below = math.floor(position)
    if position >= n - 1:
        return ordered[-1]
    a, b = ordered[below], ordered[below + 1]
    t = position - below
    return b - (b - a) * (1 - t) if t >= 0.5 else a + (b - a) * t  # numpy's two-sided lerp


def _born_inside(young: _Object, box: Any, since: int) -> bool:
    """Whether ``young`` was first seen after ``since`` (device ticks) with ``SPLIT_BORN_INSIDE`` of
    its first box inside ``box`` (None: no box)."""
    if box is None or young.first_seen < since:
        return False
    return _share_inside(young.appearances[0].bbox, box) >= SPLIT_BORN_INSIDE


def _stacked(observations: Sequence[Observation], across_share: float = 0.5, depth_m: float = STACKED_M,
             overlap_share: float = 0.25, gap_px: float = math.inf) -> np.ndarray:
    """N×N: clusters stacked one above the other at one depth (within ``depth_m``), sharing at least
    ``across_share`` of the narrower one's width (negative: apart across by at most that share of
    it), overlapping by at most ``overlap_share`` of the shorter one's height and apart by at most
    ``gap_px`` — a head above a body, legs below a torso an occluder cut off."""
    boxes, _depth, across, down, apart = _pairwise(observations)
    width, height = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    return (across >= across_share * np.minimum(width[:, None], width[None, :])) & (down >= -gap_px) \
        & (down <= overlap_share * np.minimum(height[:, None], height[None, :])) & (apart <= depth_m)


def _touching(observations: Sequence[Observation]) -> np.ndarray:
    """N×N: stacked clusters that touch (a vertical gap of at most ``TOUCH_PX``, an overlap of at most
    ``CONTINUE_OVERLAP`` of the shorter one's height, apart across by at most −``SHARE_ACROSS`` of
    the narrower one's width, depths within ``STACKED_M``)."""
    return _stacked(observations, SHARE_ACROSS, STACKED_M, CONTINUE_OVERLAP, TOUCH_PX)


def _bridged(observations: Sequence[Observation]) -> np.ndarray:
    """N×N: stacked clusters (as :func:`_touching`, at any gap) whose gap a nearer cluster (by more
    than ``STACKED_M``) covers: its box spans the gap's rows and the columns the two share (or, for
    two apart across, the columns between them) — a head and legs an occluder's arm cut apart."""
    boxes, depth, _across, _down, _apart = _pairwise(observations)
    x0, y0, x1, y1 = boxes.T
    gap_top, gap_bottom = np.minimum(y1[:, None], y1[None, :]), np.maximum(y0[:, None], y0[None, :])
    left, right = np.maximum(x0[:, None], x0[None, :]), np.minimum(x1[:, None], x1[None, :])
    covers = (y0[:, None, None] <= gap_top[None] + SPLIT_SLACK_PX) & (y1[:, None, None] >= gap_bottom[None] - SPLIT_SLACK_PX) \
        & (x0[:, None, None] <= left[None] + SPLIT_SLACK_PX) & (x1[:, None, None] >= right[None] - SPLIT_SLACK_PX) \
        & (depth[:, None, None] < np.minimum(depth[:, None], depth[None, :])[None] - STACKED_M)  # k covers i, j
    apart = gap_bottom > gap_top  # a gap between them, not an overlap
    return _stacked(observations, SHARE_ACROSS, STACKED_M, CONTINUE_OVERLAP) & apart & covers.any(axis=0)


def _hidden_between(boxes: np.ndarray, depths: np.ndarray, box: np.ndarray, z: float,
                    observations: Sequence[Observation]) -> np.ndarray:
    """For each of ``boxes`` (M×4, at ``depths``): whether a cluster nearer than both it and ``box``
    (at ``z``) by more than ``STACKED_M`` covers the columns between the two, overlapping both
    vertically — something that walked from there to here could have stayed hidden behind it."""
    left = np.minimum(boxes[:, 2], box[2])  # the gap between the two boxes: [left, right]
    right = np.maximum(boxes[:, 0], box[0])
    covered = _covered(left, right, np.maximum(boxes[:, 1], box[1]), np.minimum(boxes[:, 3], box[3]),
                       np.minimum(depths, z), observations)
    return covered & (right > left)


def _covered(left: np.ndarray, right: np.ndarray, top: np.ndarray, bottom: np.ndarray, depth: np.ndarray,
             observations: Sequence[Observation]) -> np.ndarray:
    """Elementwise over the (broadcast) arguments: whether a cluster of ``observations`` nearer
    than ``depth`` by more than ``STACKED_M`` spans the columns ``left``..``right`` (within
    ``SPLIT_SLACK_PX``) and reaches into the rows between ``top`` and ``bottom`` (what two things
    beside each other both overlap vertically) — something in front that hides the gap."""
    boxes, near_z = _pairwise(observations)[:2]
    x0, y0, x1, y1 = boxes.T
    return ((x0 <= left[..., None] + SPLIT_SLACK_PX) & (x1 >= right[..., None] - SPLIT_SLACK_PX)
            & (y0 < bottom[..., None]) & (y1 > top[..., None]) & (near_z < depth[..., None] - STACKED_M)).any(axis=-1)


def _enclosed(observations: Sequence[Observation]) -> np.ndarray:
    """N×N: one box lying mostly (``ABSORB_SHARE``) inside the other at about its depth (within
    ``MOVED_ON_M``) — an arm or the far leg inside a person's silhouette, not someone beside them."""
    inside = _inside(observations)
    return (inside | inside.T) & (_pairwise(observations)[4] <= MOVED_ON_M)


def _inside(observations: Sequence[Observation]) -> np.ndarray:
    """N×N: box i lies mostly (``ABSORB_SHARE`` of its area) inside box j."""
    boxes, _depth, across, down, _apart = _pairwise(observations)
    own = np.maximum((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]), 1.0)
    return np.maximum(across, 0) * np.maximum(down, 0) >= ABSORB_SHARE * own[:, None]


_Pairwise = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
_last_pairwise: tuple[tuple[Observation, ...], _Pairwise] | None = None


def _pairwise(observations: Sequence[Observation]) -> _Pairwise:
    """The boxes (N×4), the depths (N) and, N×N, how far each two overlap across and down, pixels
    (negative: a gap), and how far apart their depths are, metres. Read-only arrays: the last
    result is kept and given again for the same observation objects (a frame asks up to six
    times)."""
    global _last_pairwise
    key = tuple(observations)
    last = _last_pairwise  # (one read: another thread may replace it, never half of it)
    if last is not None and len(last[0]) == len(key) and all(a is b for a, b in zip(last[0], key)):
        return last[1]
    boxes = np.array([o.bbox for o in observations], dtype=np.float64).reshape(-1, 4)
    depth = np.array([o.centroid_m[2] for o in observations], dtype=np.float64)
    across = np.minimum(boxes[:, None, 2], boxes[None, :, 2]) - np.maximum(boxes[:, None, 0], boxes[None, :, 0])
    down = np.minimum(boxes[:, None, 3], boxes[None, :, 3]) - np.maximum(boxes[:, None, 1], boxes[None, :, 1])
    result = (boxes, depth, across, down, np.abs(depth[:, None] - depth[None, :]))
    for array in result:
        array.flags.writeable = False
    _last_pairwise = key, result  # (the key holds the observations: their ids cannot be reused meanwhile)
    return result


def _split(observations: Sequence[Observation]) -> np.ndarray:
    """N×N: clusters at one depth (within ``STACKED_M``) on either side of a nearer cluster (by more
    than ``STACKED_M``) that covers the gap between them and overlaps both vertically — the two
    sides of something a passer in front of it cuts in two."""
    n = len(observations)
    boxes, depth, _across, _down, apart = _pairwise(observations)
    x0, y0, x1, y1 = boxes.T
    # the gap between i's right side and j's left side (i left of j)
    hidden = _covered(x1[:, None], x0[None, :], np.maximum(y0[:, None], y0[None, :]),
                      np.minimum(y1[:, None], y1[None, :]), np.minimum(depth[:, None], depth[None, :]), observations)
    pair = (x1[:, None] <= x0[None, :] + SPLIT_SLACK_PX) & (apart <= STACKED_M)
    split = pair & hidden & ~np.eye(n, dtype=bool)
    return split | split.T


def _enclosed_share(observations: Sequence[Observation], result: list[int | None],
                    boxes_before: dict[int, Any]) -> None:
    """A patch of a larger thing seen through a gap takes that thing's object: a cluster lying
    mostly (``ABSORB_SHARE``) inside the box of a matched cluster with at least ``ENCLOSING_AREA``
    times its pixels, at its depth (``ENCLOSED_DEPTH_M``), gets that cluster's object (of several,
    the largest's). Left to its best match, a patch of wall between someone's legs takes the
    person's track when their legs vanish behind a passer, and the person, coming out, a new one.

    A cluster matched to another object keeps it when less than ``ABSORB_SHARE`` of it lies inside
    the larger one's object's box of the frame before (``boxes_before``): the larger cluster grew over
    it, having merged with what it belongs to (someone's upper body run together with the cabinet
    their legs stand beside)."""
    if len(observations) < 2:
        return
    areas = np.array([o.area for o in observations], dtype=np.float64)
    hosts = _inside(observations) & (areas[None, :] >= ENCLOSING_AREA * areas[:, None]) \
        & (_pairwise(observations)[4] <= ENCLOSED_DEPTH_M)  # piece × host
    pieces = np.flatnonzero(hosts.any(axis=1))
    # the larger first: a host's own object is settled before its pieces take it
    for j in pieces[np.argsort(-areas[pieces], kind="stable")].tolist():
        object_id = _largest_host_object(hosts[j], result, areas)
        if object_id is None or object_id == result[j]:
            continue
        before = boxes_before.get(object_id)
        if result[j] is not None and before is not None and _share_inside(observations[j].bbox, before) < ABSORB_SHARE:
            continue
        result[j] = object_id


def _behind_share(observations: Sequence[Observation], result: list[int | None]) -> None:
    """Of two clusters at one depth, one overlapping the other's lower part (see ``BEHIND_ACROSS``;
    a matched one's parts measured on the rows of all its object's clusters), an unmatched one takes
    the matched one's object; of several, the largest's."""
    if None not in result or len(observations) < 2:
        return
    rows = np.array([o.bbox[1::2] for o in observations], dtype=np.float64)
    # a matched cluster's upper part is its object's: the head may be a cluster of its own above it
    for object_id in {k for k in result if k is not None}:
        members = [k for k, owner in enumerate(result) if owner == object_id]
        rows[members] = rows[members, 0].min(), rows[members, 1].max()
    boxes, _depth, across, down, apart = _pairwise(observations)
    width, height = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    areas = np.array([o.area for o in observations], dtype=np.float64)
    lower = (boxes[:, None, 1] >= rows[None, :, 0] + BEHIND_TOP * (rows[:, 1] - rows[:, 0])[None, :])  # i in j's lower part
    behind = (lower | lower.T) & (across >= BEHIND_ACROSS * np.minimum(width[:, None], width[None, :])) \
        & (down >= BEHIND_DOWN * np.minimum(height[:, None], height[None, :])) & (apart <= STACKED_M) \
        & (np.maximum(areas[:, None], areas[None, :]) < BEHIND_AREA * np.minimum(areas[:, None], areas[None, :]))
    for j in np.flatnonzero(behind.any(axis=1)).tolist():
        if result[j] is None:
            result[j] = _largest_host_object(behind[j], result, areas)


def _largest_host_object(hosts: np.ndarray, result: list[int | None], areas: np.ndarray) -> int | None:
    """The object of the largest matched cluster of ``hosts`` (a boolean row), None if none is matched."""
    matched = [k for k in np.flatnonzero(hosts).tolist() if result[k] is not None]
    return result[max(matched, key=lambda k: areas[k])] if matched else None


def _whole_first(order: list[tuple[bool, float, int, int]], observations: Sequence[Observation]) \
        -> list[tuple[bool, float, int, int]]:
    """Re-identification's pairs (young, score, cluster, old object), sorted, reordered so that
    of the clusters fitting one old object at the depth of its best-fitting one, the largest comes
    first: the whole of someone coming out from behind another, not a piece of them (a leg fits a
    piece of them as well). Old objects keep the order of their best pairs."""
    if len(order) < 2:
        return order
    lead: dict[int, tuple[bool, float, int, int]] = {}
    for pair in order:
        lead.setdefault(pair[3], pair)

    def rank(pair: tuple[bool, float, int, int]) -> tuple[bool, float, int, float, float]:
        _young, d, i, old_id = pair
        young, best, k, _old = lead[old_id]
        at_depth = abs(observations[i].centroid_m[2] - observations[k].centroid_m[2]) <= STACKED_M
        return young, best, old_id, -float(observations[i].area) if at_depth else 0.0, d
    return sorted(order, key=rank)


def _seen_at_depth(obj: _Object, z: float) -> bool:
    """Whether one of ``obj``'s kept appearances lies at depth ``z`` (within ``STACKED_M``)."""
    return any(abs(a.centroid[2] - z) <= STACKED_M for a in obj.appearances)


def _once_as_large(obj: _Object, obs: Observation) -> bool:
    """Whether one of ``obj``'s kept appearances was at least ``ONCE_SIZE`` times ``obs``'s size
    (pixels × depth²: the size whatever the distance)."""
    size = obs.area * obs.centroid_m[2] ** 2
    return any(a.area * a.centroid[2] ** 2 >= ONCE_SIZE * size for a in obj.appearances)


def _largest(observations: Sequence[Observation], ids: Sequence[int | None]) -> dict[int, int]:
    """Each object's largest cluster (pieces of one thing share an object): object id → index, the
    first of equal areas."""
    largest: dict[int, int] = {}
    for i, object_id in enumerate(ids):
        if object_id is not None and (object_id not in largest or observations[i].area > observations[largest[object_id]].area):
            largest[object_id] = i
    return largest


def _common_area(a: Any, b: Any) -> float:
    """The area two boxes (x0, y0, x1, y1) have in common, pixels."""
    return max(min(a[2], b[2]) - max(a[0], b[0]), 0) * max(min(a[3], b[3]) - max(a[1], b[1]), 0)


def _share_inside(a: Any, b: Any) -> float:
    """The share of box ``a``'s area that lies inside box ``b``."""
    return _common_area(a, b) / max(_box_area(a), 1)


def _box_area(b: Any) -> float:
    return (b[2] - b[0]) * (b[3] - b[1])


def _side(bbox: Any, p: TrackingParams) -> int:
    """-1 for a box touching the image's left border, 1 for its right, else 0."""
    return -1 if bbox[0] <= 1 else 1 if bbox[2] >= p.width - 1 else 0


def _at_border(bbox: Any, p: TrackingParams) -> bool:
    x0, y0, x1, y1 = bbox
    return x0 <= 1 or y0 <= 1 or x1 >= p.width - 1 or y1 >= p.height - 1


def _pixel_distance(obs: Observation, u: float, v: float) -> float:
    """0 when point (u, v) falls on a set cell of the cluster's mask, else the distance to the nearest
    set cell's rectangle, pixels."""
    x0, y0, x1, y1 = obs.bbox
    sx, sy = (x1 - x0) / MASK_SIZE, (y1 - y0) / MASK_SIZE
    rows, cols = np.nonzero(obs.mask)
    left, top = x0 + cols * sx, y0 + rows * sy
    dx = np.maximum(np.maximum(left - u, u - (left + sx)), 0.0)
    dy = np.maximum(np.maximum(top - v, v - (top + sy)), 0.0)
    return float(np.min(np.hypot(dx, dy)))
