"""Ramey et al.'s tracking (:class:`Tracker`) on synthetic observations built from small masks.

Timestamps are device time in 60 MHz ticks; a frame at 30 fps is 2 000 000 ticks.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
import pytest

from kinect_service.perception import tracking
from kinect_service.perception.clusters import MASK_SIZE
from kinect_service.perception.hausdorff import d22
from kinect_service.perception.payload import Observation
from kinect_service.perception.tracking import (
    TICKS_PER_S,
    SelectionError,
    Tracker,
    TrackingParams,
)

FRAME = TICKS_PER_S // 30
T0 = 7 * TICKS_PER_S  # any device time; nothing may assume it starts at 0


def rect_mask() -> np.ndarray:
    return np.ones((MASK_SIZE, MASK_SIZE), bool)


def ellipse_mask() -> np.ndarray:
    yy, xx = np.mgrid[:MASK_SIZE, :MASK_SIZE] + 0.5
    return ((xx - 16) / 16) ** 2 + ((yy - 16) / 16) ** 2 <= 1.0


def obs(bbox, z: float = 2.0, mask: np.ndarray | None = None, x_m: float | None = None) -> Observation:
    """A cluster with box ``bbox`` at depth ``z``: its pixel centroid the box centre, its 3-D
    centroid on the ray through it (a 525 px focal length)."""
    x0, y0, x1, y1 = bbox
    mask = rect_mask() if mask is None else mask
    area = max(1, round(float((x1 - x0) * (y1 - y0) * mask.mean())))
    u, v = (x0 + x1) / 2, (y0 + y1) / 2
    x = (u - 320) * z / 525 if x_m is None else x_m
    return Observation((int(x0), int(y0), int(x1), int(y1)), area, (u, v), (x, (v - 240) * z / 525, z), mask)


def shifted(bbox, dx: int = 0, dy: int = 0):
    x0, y0, x1, y1 = bbox
    return (x0 + dx, y0 + dy, x1 + dx, y1 + dy)


def _seen_then_hidden(tracker: Tracker, clusters: list[Observation], seen: int, hidden: int) -> tuple[list[int], int]:
    """``clusters`` seen for ``seen`` frames from T0, then nothing for ``hidden``: their ids, and the
    next frame's time."""
    t = T0
    for _ in range(seen):
        ids = tracker.update(clusters, t).ids
        t += FRAME
    for _ in range(hidden):
        tracker.update([], t)
        t += FRAME
    return ids, t


# --- identity over frames -------------------------------------------------------------------------
def test_a_cluster_moving_a_little_keeps_its_id_over_frames():
    tracker = Tracker()
    box = (100, 120, 180, 400)
    ids = []
    for k in range(60):
        frame = tracker.update([obs(shifted(box, 3 * k, k % 3), 2.0 + 0.005 * k, ellipse_mask())], T0 + k * FRAME)
        ids += frame.ids
    assert len(set(ids)) == 1
    assert tracker.live_tracks() == ids[:1]
    track = tracker.current().tracks[0]
    assert track["id"] == ids[0] and track["seen"] == 60
    assert track["age_s"] == pytest.approx(59 / 30, abs=1e-3)  # device time since first seen


def test_a_far_away_cluster_starts_a_new_object():
    tracker = Tracker()
    left, right = (40, 100, 120, 380), (480, 90, 580, 400)
    first = tracker.update([obs(left)], T0).ids[0]
    second = tracker.update([obs(shifted(left, 2)), obs(right, 3.0)], T0 + FRAME).ids
    assert second[0] == first and second[1] != first
    # the only cluster jumping across the image is not the same object either
    t = T0 + 2 * FRAME
    jumped = tracker.update([obs(shifted(right, 2), 3.0), obs((300, 20, 360, 60), 1.0)], t).ids
    assert jumped[0] == second[1] and jumped[1] not in (first, second[1])


def test_one_object_gets_at_most_one_cluster_per_frame_as_in_the_paper():
    tracker = Tracker(TrackingParams(reidentify=False, share_pieces=False, continue_pieces=False, join_pieces=False))
    box = (200, 100, 300, 400)
    first = None
    for k in range(5):
        first = tracker.update([obs(box)], T0 + k * FRAME).ids[0]
    # the object splits in two halves, both close to it in box and depth
    ids = tracker.update([obs((200, 100, 300, 250)), obs((200, 250, 300, 400))], T0 + 5 * FRAME).ids
    assert len(set(ids)) == 2 and first in ids
    # two near-copies of it: one keeps the id, the other is new
    ids = tracker.update([obs(shifted(box, 1)), obs(shifted(box, -1))], T0 + 6 * FRAME).ids
    assert len(set(ids)) == 2 and first in ids


# --- pieces of one thing ---------------------------------------------------------------------------
def _walk_in(tracker: Tracker, box, frames: int = 5, z: float = 2.0) -> int:
    for k in range(frames):
        first = tracker.update([obs(box, z)], T0 + k * FRAME).ids[0]
    return first


def test_stacked_halves_share_the_object_and_its_track_is_the_box_around_them():
    tracker = Tracker(TrackingParams(reidentify=False))
    first = _walk_in(tracker, (200, 100, 300, 400))
    upper, lower = obs((200, 100, 300, 250)), obs((202, 252, 300, 400))
    frame = tracker.update([upper, lower], T0 + 5 * FRAME)
    assert frame.ids == [first, first]
    (track,) = frame.tracks
    assert track["bbox"] == [200, 100, 300, 400]
    # the position is the mean of both pieces' points: their centroids weighted by area
    expected = np.average([upper.centroid_m, lower.centroid_m], axis=0, weights=[upper.area, lower.area])
    assert track["position_m"] == pytest.approx(list(expected))
    # only the larger piece became an appearance: the object still matches the whole next frame
    assert tracker.update([obs((200, 100, 300, 400))], T0 + 6 * FRAME).ids == [first]


def test_a_track_selected_between_frames_has_its_published_position_as_the_targets():
    """Selected after the frame, the target's position is the track's own (the mean over its
    pieces), not the position of one of them."""
    tracker = Tracker(TrackingParams(reidentify=False))
    first = _walk_in(tracker, (200, 100, 300, 400))
    upper, lower = obs((200, 100, 300, 250), 2.0), obs((202, 252, 300, 400), 2.2)
    frame = tracker.update([upper, lower], T0 + 5 * FRAME)
    assert frame.ids == [first, first]
    tracker.select_none()
    tracker.select_track(first)
    (track,) = frame.tracks
    assert tracker.target_json()["position_m"] == track["position_m"]
    assert tracker.target_json()["position_m"] != list(upper.centroid_m)


def test_halves_at_different_depths_or_side_by_side_do_not_share():
    tracker = Tracker(TrackingParams(reidentify=False))
    first = _walk_in(tracker, (200, 100, 300, 400))
    # the lower half 0.5 m behind: something else
    ids = tracker.update([obs((200, 100, 300, 250)), obs((200, 250, 300, 400), 2.5)], T0 + 5 * FRAME).ids
    assert len(set(ids)) == 2 and first in ids
    # two near-copies side by side overlap in height: not stacked, two things
    ids = tracker.update([obs((200, 100, 300, 400)), obs((202, 100, 302, 400))], T0 + 6 * FRAME).ids
    assert len(set(ids)) == 2 and first in ids


def test_the_two_sides_of_a_person_a_passer_cuts_in_two_share_their_object():
    tracker = Tracker(TrackingParams(reidentify=False))
    first = _walk_in(tracker, (200, 100, 300, 400), z=4.0)
    passer = obs((240, 0, 262, 480), 2.0)
    left, right = obs((200, 100, 240, 400), 4.0), obs((262, 100, 300, 400), 4.0)
    ids = tracker.update([left, passer, right], T0 + 5 * FRAME).ids
    assert ids[0] == ids[2] == first and ids[1] != first
    # without the nearer cluster between them, the same two boxes are two things
    tracker = Tracker(TrackingParams(reidentify=False))
    first = _walk_in(tracker, (200, 100, 300, 400), z=4.0)
    ids = tracker.update([left, right], T0 + 5 * FRAME).ids
    assert len(set(ids)) == 2


def test_an_unmatched_piece_entering_at_the_border_above_a_matched_one_joins_it():
    tracker = Tracker(TrackingParams(reidentify=False))
    legs = (600, 300, 640, 400)
    first = _walk_in(tracker, legs, z=3.0)
    head = obs((620, 100, 640, 280), 3.05, ellipse_mask())  # new, unlike the legs
    assert tracker.update([obs(legs, 3.0), head], T0 + 5 * FRAME).ids == [first, first]
    # a box 0.3 m behind the person's legs is not a part of them
    tracker = Tracker(TrackingParams(reidentify=False))
    first = _walk_in(tracker, legs, z=3.0)
    ids = tracker.update([obs(legs, 3.0), obs((620, 100, 640, 280), 3.3, ellipse_mask())], T0 + 5 * FRAME).ids
    assert ids[0] == first and ids[1] != first


def test_pieces_joined_again_keep_the_oldest_id():
    tracker = Tracker(TrackingParams(share_pieces=False, continue_pieces=False))
    whole = (200, 100, 300, 400)
    first = _walk_in(tracker, whole)
    # an occluder cuts it: the upper part keeps the id, the lower part starts a new object
    t = T0 + 5 * FRAME
    pieces = [(200, 100, 300, 230), (200, 300, 300, 400)]
    for k in range(6):
        ids = tracker.update([obs(b) for b in pieces], t + k * FRAME).ids
    assert ids[0] == first and ids[1] != first
    young = ids[1]
    # whole again: whichever object the cluster matched, the oldest identity goes on, the piece ends
    ids = tracker.update([obs(whole)], t + 6 * FRAME).ids
    assert ids == [first] and young not in tracker.live_tracks()
    assert tracker.absorbed >= 1


def test_pieces_are_not_absorbed_by_a_cluster_at_another_depth():
    tracker = Tracker(TrackingParams(share_pieces=False, reidentify_threshold=0.01))
    small = (240, 200, 270, 260)
    first = _walk_in(tracker, small, z=3.0)
    # the small thing vanishes behind a large one 1 m in front of it: it is not a part of it
    ids = tracker.update([obs((180, 100, 330, 420), 2.0)], T0 + 5 * FRAME).ids
    assert ids != [first] and first in tracker.live_tracks()


def test_a_whole_coming_back_beside_the_piece_left_of_it_takes_its_id(monkeypatch):
    def run(z: float = 2.0) -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(share_pieces=False, absorb_pieces=False))
        first = _walk_in(tracker, (200, 100, 300, 400), frames=10)
        piece = obs((250, 250, 300, 400))  # an occluder hides all but its lower right part
        t = T0 + 10 * FRAME
        for k in range(5):
            assert tracker.update([piece], t + k * FRAME).ids == [first]
        # the rest of it comes back beside what is left of the piece: a new cluster, far larger
        ids = tracker.update([obs((180, 100, 250, 400), z), obs((250, 300, 280, 400))], t + 5 * FRAME).ids
        return first, ids
    first, ids = run()
    assert ids == [first, first]
    # 0.45 m behind where the object was ever seen (within reidentify_m of it): something else
    # (a person walking behind a low box, whose legs came out beside what is left of the box)
    first, ids = run(2.45)
    assert ids[1] == first and ids[0] != first
    monkeypatch.setattr(tracking, "ON_PIECE", 0.0)  # only objects unseen in the frame
    first, ids = run()
    assert ids[1] == first and ids[0] != first


def test_a_cluster_at_the_border_is_not_taken_for_what_is_left_beside_it():
    """Someone walking in at the image border past a crate whose box they partly hide: a sliver of
    the crate is left beside them, and the crate was once about their size. Away from the border
    the rule takes them for the crate (what it is there for: a person coming back whole beside the
    sliver that kept their track); at the border, where the cut shape says little, it does not."""
    def run(dx: int) -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(share_pieces=False, absorb_pieces=False))
        crate = tracker.update([obs(shifted((0, 300, 60, 400), dx), 3.3)], T0).ids[0]
        for k in range(1, 10):
            tracker.update([obs(shifted((0, 300, 60, 400), dx), 3.3)], T0 + k * FRAME)
        walker, sliver = obs(shifted((0, 200, 40, 400), dx), 3.2), obs(shifted((0, 330, 10, 400), dx), 3.3)
        return crate, tracker.update([walker, sliver], T0 + 10 * FRAME).ids
    crate, ids = run(100)
    assert ids == [crate, crate]
    crate, ids = run(0)
    assert ids[1] == crate and ids[0] != crate


def test_reidentification_looks_where_an_occluded_object_walked_on_to():
    def run(motion: bool) -> tuple[int, int]:
        tracker = Tracker(TrackingParams(reidentify_motion=motion, share_pieces=False, absorb_pieces=False))
        box = (100, 100, 160, 400)

        def walker(k: int) -> Observation:  # walking right at 1 m/s, 4 m away (4.4 px per frame)
            return obs(shifted(box, round(4.4 * k)), 4.0, x_m=-1.5 + k / 30)

        for k in range(15):
            first = tracker.update([walker(k)], T0 + k * FRAME).ids[0]
        # hidden for 0.8 s behind a nearer thing, it comes out 0.83 m from where it was last seen
        occluder = obs((300, 0, 340, 480), 1.5)
        out = 14 + 25
        tracker.update([occluder], T0 + (out - 1) * FRAME)
        ids = tracker.update([walker(out), occluder], T0 + out * FRAME).ids
        return first, ids[0]
    first, again = run(True)
    assert again == first
    first, again = run(False)
    assert again != first  # 1.2 m from where it was last seen: beyond reidentify_m without the motion


# --- forgetting in device time ----------------------------------------------------------------------
@pytest.fixture
def no_host_clock(monkeypatch):
    """Any use of the host clock by the test's own thread (the tracker runs there) fails it; other
    threads (an emulator left running by an earlier test) keep their clock."""
    me = threading.current_thread()

    def patched(original):
        def clock(*args):
            if threading.current_thread() is me:
                raise AssertionError("the tracker read the host clock")
            return original(*args)
        return clock

    for name in ("time", "time_ns", "monotonic", "monotonic_ns", "perf_counter", "perf_counter_ns",
                 "process_time", "process_time_ns"):
        monkeypatch.setattr(time, name, patched(getattr(time, name)))


def test_objects_are_forgotten_after_forget_s_of_device_time_however_fast_update_is_called(no_host_clock):
    params = TrackingParams(forget_s=2.0)
    box = (100, 100, 200, 300)

    def seen_then_idle(idle_updates: int, gap_s: float) -> Tracker:
        tracker = Tracker(params)
        for k in range(20):
            tracker.update([obs(box)], T0 + k * FRAME)
        last = T0 + 19 * FRAME
        for j in range(1, idle_updates + 1):  # many quick calls or one: only device time counts
            tracker.update([], last + int(gap_s * TICKS_PER_S * j / idle_updates))
        return tracker

    for calls in (1, 7, 2000):
        assert len(seen_then_idle(calls, 1.95).live_tracks()) == 1, calls
        assert seen_then_idle(calls, 2.05).live_tracks() == [], calls


def test_passing_fragments_are_forgotten_sooner(no_host_clock):
    tracker = Tracker(TrackingParams(forget_s=5.0, tentative_seen=5, tentative_forget_s=0.5))
    tracker.update([obs((100, 100, 200, 300))], T0)  # seen once: a fragment
    tracker.update([], T0 + int(0.45 * TICKS_PER_S))
    assert len(tracker.live_tracks()) == 1
    tracker.update([], T0 + int(0.55 * TICKS_PER_S))
    assert tracker.live_tracks() == []


def test_a_timestamp_going_back_more_than_forget_s_clears_the_objects():
    tracker = Tracker(TrackingParams(forget_s=3.0))
    box = (100, 100, 200, 300)
    for k in range(10):
        frame = tracker.update([obs(box)], T0 + 60 * TICKS_PER_S + k * FRAME)
    old_id = frame.ids[0]
    tracker.select_track(old_id)
    now = T0 + 60 * TICKS_PER_S + 9 * FRAME
    # back by less than forget_s (a late frame): kept
    assert tracker.update([obs(box)], now - 2 * TICKS_PER_S).ids == [old_id]
    assert tracker.target == old_id
    # back by more (a replay that started over): every object and the target are gone
    frame = tracker.update([obs(box)], now - 10 * TICKS_PER_S)
    assert frame.ids[0] != old_id
    assert tracker.live_tracks() == frame.ids
    assert tracker.target is None and frame.target is None


# --- the distance -----------------------------------------------------------------------------------
def test_age_weighting_makes_an_old_appearance_lose_to_a_recent_one():
    """A: 10 px off the new cluster but last seen 2 s ago; B: 20 px off, seen one frame ago.
    Unweighted A is nearer (0.025 against 0.05); weighted by 1 + age/τ (τ = 1 s) A costs 0.075."""
    cluster = (200, 100, 300, 400)

    def run(tau_s: float) -> tuple[int, int, int]:
        tracker = Tracker(TrackingParams(tau_s=tau_s, position_weight=0.0, reidentify=False))
        t = T0
        for _ in range(20):  # A at 4.5 m
            a = tracker.update([obs(shifted(cluster, 10), 4.5, x_m=0.0)], t).ids[0]
            t += FRAME
        for _ in range(60):  # then B, 2.5 m nearer (outside A's 3-D gate while A is recent), for 2 s
            b = tracker.update([obs(shifted(cluster, 20), 2.0, x_m=0.0)], t).ids[0]
            t += FRAME
        assert a != b and sorted(tracker.live_tracks()) == sorted([a, b])
        # the new cluster at 2 m, within the gates of both (A's has grown with its age)
        return a, b, tracker.update([obs(cluster, 2.0, x_m=0.0)], t).ids[0]

    a, b, winner = run(tau_s=1.0)
    assert winner == b
    a, b, winner = run(tau_s=1e6)  # practically no age weighting: the better box wins
    assert winner == a


def test_the_match_threshold_is_respected():
    box = (100, 100, 200, 300)

    def matches(dx: int, threshold: float) -> bool:
        params = TrackingParams(match_threshold=threshold, gate_m=None, position_weight=0.0, reidentify=False)
        tracker = Tracker(params)
        first = tracker.update([obs(box)], T0).ids[0]
        # same timestamp: age 0, weight 1; identical masks: d22 = 0; d_final = 2·dx / 800
        return tracker.update([obs(shifted(box, dx))], T0).ids[0] == first

    assert math.hypot(640, 480) == 800
    assert matches(116, 0.3)  # 0.29
    assert not matches(124, 0.3)  # 0.31
    assert matches(300, 0.8)  # 0.75
    assert not matches(340, 0.8)  # 0.85


def test_position_weight_picks_of_two_equally_fitting_objects_the_one_at_the_clusters_depth():
    cluster = (200, 100, 300, 400)
    params = TrackingParams(gate_m=None, reidentify=False)  # no gate: the position term alone decides
    for depth in (2.0, 2.6):
        tracker = Tracker(params)
        near, far = tracker.update([obs(shifted(cluster, -4), 2.0, x_m=0.0), obs(shifted(cluster, 4), 2.6, x_m=0.0)],
                                   T0).ids
        assert near != far
        winner = tracker.update([obs(cluster, depth, x_m=0.0)], T0 + FRAME).ids[0]
        assert winner == (near if depth == 2.0 else far), depth


# --- the early stop against an exhaustive search ---------------------------------------------------
def _reference_assignment(params: TrackingParams, history: dict[int, list[tuple[Observation, int]]],
                          observations: list[Observation], now: int) -> list[int | None]:
    """Every cluster against every kept appearance of every object, no early stop; pairs taken
    greedily by increasing d_final, each object once, only below the threshold."""
    diag = math.hypot(params.width, params.height)
    cost: dict[tuple[int, int], float] = {}
    for i, o in enumerate(observations):
        for object_id, apps in history.items():
            best = math.inf
            for a, t in apps[-params.history:]:
                age = max(now - t, 0) / TICKS_PER_S
                weight = 1 + age / params.tau_s
                apart = math.dist(o.centroid_m, a.centroid_m)
                if params.gate_m is not None and apart > params.gate_m + params.gate_mps * age:
                    continue
                rough = sum(abs(p - q) for p, q in zip(o.bbox, a.bbox)) / diag + params.position_weight * apart
                best = min(best, weight * rough + weight * d22(o.mask, a.mask) / MASK_SIZE)
            cost[i, object_id] = best
    result: list[int | None] = [None] * len(observations)
    taken: set[int] = set()
    for (i, object_id), d in sorted(cost.items(), key=lambda kv: kv[1]):
        if d >= params.match_threshold:
            break
        if result[i] is None and object_id not in taken:
            result[i] = object_id
            taken.add(object_id)
    return result


def _random_mask(rng: np.random.Generator) -> np.ndarray:
    yy, xx = np.mgrid[:MASK_SIZE, :MASK_SIZE] + 0.5
    cx, cy, rx, ry = rng.uniform(10, 22), rng.uniform(10, 22), rng.uniform(6, 18), rng.uniform(6, 18)
    mask = ((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 <= 1.0
    mask ^= rng.random(mask.shape) < 0.05
    if not mask.any():
        mask[16, 16] = True
    return mask


@pytest.mark.parametrize("seed", range(6))
def test_the_early_stop_gives_the_same_matches_as_an_exhaustive_search(seed):
    rng = np.random.default_rng(seed)
    # large history, nothing forgotten: an object's appearances are all the clusters it was given
    params = TrackingParams(history=1000, forget_s=1000.0, tentative_seen=1, reidentify=False, inherit_target=False,
                            share_pieces=False, absorb_pieces=False, join_pieces=False,
                            tau_s=float(rng.uniform(0.3, 3.0)), match_threshold=float(rng.uniform(0.3, 1.2)),
                            position_weight=float(rng.choice([0.0, 1.0])),
                            gate_m=None if seed % 3 == 0 else 0.5)
    tracker = Tracker(params)
    history: dict[int, list[tuple[Observation, int]]] = {}
    bases = [(int(rng.integers(0, 500)), int(rng.integers(0, 350)), float(rng.uniform(1.0, 5.0))) for _ in range(8)]
    t = T0
    compared = matched = 0
    for _frame in range(25):
        t += int(rng.integers(1, 12)) * FRAME
        observations = []
        for x, y, z in (bases[j] for j in rng.choice(len(bases), int(rng.integers(1, 7)), replace=False)):
            x0, y0 = x + int(rng.integers(-30, 31)), y + int(rng.integers(-30, 31))
            w, h = int(rng.integers(20, 140)), int(rng.integers(20, 130))
            x0, y0 = min(max(x0, 0), 639 - w), min(max(y0, 0), 479 - h)
            observations.append(obs((x0, y0, x0 + w, y0 + h), z + float(rng.normal(0, 0.2)), _random_mask(rng)))
        expected = _reference_assignment(params, history, observations, t)
        ids = tracker.update(observations, t).ids
        assert len(set(ids)) == len(ids)  # one cluster per object
        for i, (want, got) in enumerate(zip(expected, ids)):
            if want is None:
                assert got not in history, f"cluster {i} matched {got}; the exhaustive search found no match"
            else:
                assert got == want, f"cluster {i}: {got}, the exhaustive search {want}"
                matched += 1
            compared += 1
            history.setdefault(got, []).append((observations[i], t))
    assert matched >= 10 and compared - matched >= 5  # the scenes exercise both outcomes


# --- selection --------------------------------------------------------------------------------------
def test_select_track_refuses_an_unknown_id():
    tracker = Tracker()
    track = tracker.update([obs((10, 10, 100, 100))], T0).ids[0]
    for bad in (track + 1, -1, True, "1", None, 1.0 * track):
        with pytest.raises(SelectionError) as err:
            tracker.select_track(bad)
        assert err.value.field == "track"
    assert tracker.target is None
    assert tracker.select_track(track) == track and tracker.target == track


def test_select_pixel_with_no_clusters_is_refused():
    tracker = Tracker()
    with pytest.raises(SelectionError) as err:
        tracker.select_pixel(10, 10)
    assert err.value.field == "pixel"
    tracker.update([], T0)
    with pytest.raises(SelectionError) as err:
        tracker.select_pixel(10, 10)
    assert err.value.field == "pixel"


def test_select_pixel_inside_a_cluster_picks_it_in_empty_space_the_nearest():
    tracker = Tracker()
    left, right = (50, 100, 150, 400), (400, 80, 520, 420)
    a, b = tracker.update([obs(left, 2.0, ellipse_mask()), obs(right, 3.0)], T0).ids
    assert tracker.select_pixel(100, 250) == a and tracker.target == a
    assert tracker.select_pixel(450, 300) == b
    assert tracker.select_pixel(170, 250) == a  # 20 px right of A, 230 px left of B
    assert tracker.select_pixel(380, 50) == b
    # an ellipse's empty box corner is outside its mask: the distance is to the mask, not the box
    tracker = Tracker()
    _, rect = tracker.update([obs((100, 100, 228, 228), 2.0, ellipse_mask()), obs((236, 100, 300, 228), 2.0)], T0).ids
    assert tracker.select_pixel(226, 102) == rect  # in the ellipse's box corner, 23 px off it, 10 px off the rectangle


def test_select_pixel_on_a_thin_cluster_in_front_of_a_wall_picks_the_thin_one():
    """The wall's 32×32 mask (20×15 px cells) also covers the pixels of the thin pole in front of it."""
    tracker = Tracker()
    wall = obs((0, 0, 640, 480), 4.0)
    pole = obs((300, 60, 308, 460), 1.5)
    wall_id, pole_id = tracker.update([wall, pole], T0).ids
    assert tracker.select_pixel(303, 250) == pole_id
    assert tracker.select_pixel(100, 250) == wall_id  # the wall elsewhere


def test_target_json():
    tracker = Tracker()
    assert tracker.target_json() == {"track": None, "position_m": None}
    a, b = tracker.update([obs((50, 100, 150, 400), 2.0), obs((400, 80, 520, 420), 3.0)], T0).ids
    tracker.select_track(b)
    target = tracker.target_json()
    assert set(target) == {"track", "position_m"}
    assert target["track"] == b
    assert isinstance(target["position_m"], list) and len(target["position_m"]) == 3
    assert target["position_m"] == pytest.approx(list(tracker.current().observations[1].centroid_m))
    frame = tracker.update([obs((400, 80, 520, 420), 3.0)], T0 + FRAME)
    assert frame.target == b and frame.target_position == pytest.approx(frame.observations[0].centroid_m)
    # the target unseen in this frame: the track stays selected, without a position
    frame = tracker.update([obs((50, 100, 150, 400), 2.0)], T0 + 2 * FRAME)
    assert frame.ids == [a]
    assert tracker.target_json() == {"track": b, "position_m": None}
    tracker.select_none()
    assert tracker.target_json() == {"track": None, "position_m": None}


# --- the target follows a fragment grown into the whole --------------------------------------------
def _fragment_then_whole(whole_z: float, inherit: bool = True) -> tuple[int, int, int, Tracker]:
    """A head (the target) and the body below it as two tracks at 2 m, then one cluster covering both."""
    head, body = (300, 100, 340, 150), (285, 150, 355, 400)
    # (pieces neither share nor join again here: the rule under test is the target's inheritance)
    tracker = Tracker(TrackingParams(inherit_target=inherit, share_pieces=False, absorb_pieces=False))
    t = T0
    for _ in range(10):
        head_id, body_id = tracker.update([obs(head, 2.0, ellipse_mask()), obs(body, whole_z)], t).ids
        t += FRAME
    tracker.select_track(head_id)
    frame = tracker.update([obs((285, 100, 355, 400), whole_z)], t)
    assert frame.ids == [body_id]  # the whole matches the body's track
    return head_id, body_id, frame.target, tracker


def test_the_target_follows_a_larger_cluster_covering_its_last_box_at_its_depth():
    head_id, body_id, target, tracker = _fragment_then_whole(2.05)
    assert target == body_id and tracker.target_json()["track"] == body_id
    assert tracker.target_json()["position_m"] is not None
    head_id, body_id, target, _ = _fragment_then_whole(2.05, inherit=False)
    assert target == head_id


def test_the_target_does_not_follow_a_covering_cluster_a_metre_nearer():
    head_id, body_id, target, tracker = _fragment_then_whole(1.0)
    assert target == head_id and head_id in tracker.live_tracks()
    assert tracker.target_json() == {"track": head_id, "position_m": None}


def test_inheritance_compares_depths_not_centroids():
    """A selection on what shows of a person walking in (their feet) merged with the crate they pass:
    the whole person who then covers it, 0.35 m nearer, is followed, although the centroids of the
    low piece and of the whole body are 0.9 m apart."""
    tracker = Tracker()
    low = (300, 350, 340, 400)
    t = T0
    for _ in range(5):
        picked = tracker.update([obs(low, 3.3)], t).ids[0]
        t += FRAME
    tracker.select_track(picked)
    whole = obs((290, 100, 350, 400), 2.95, ellipse_mask())
    frame = tracker.update([whole], t)
    assert math.dist(whole.centroid_m, obs(low, 3.3).centroid_m) > 0.5 + 2.0 * FRAME / TICKS_PER_S
    assert frame.target == frame.ids[0] != picked and tracker.inherited == 1


# --- parameters -------------------------------------------------------------------------------------
def test_tracking_params_from_mapping_refuses_unknown_keys():
    with pytest.raises(ValueError, match="tau"):
        TrackingParams.from_mapping({"tau": 1.0})
    with pytest.raises(ValueError, match="match_treshold"):
        TrackingParams.from_mapping({"match_threshold": 0.7, "match_treshold": 0.7})
    assert TrackingParams.from_mapping({}) == TrackingParams()
    assert TrackingParams.from_mapping({"tau_s": 2, "gate_m": None}).tau_s == 2


@pytest.mark.parametrize(("name", "value"), [
    ("match_threshold", 0), ("match_threshold", -0.5), ("match_threshold", "0.8"), ("match_threshold", math.nan),
    ("tau_s", 0.0), ("tau_s", True), ("tau_s", math.inf), ("forget_s", -1), ("forget_s", None),
    ("tentative_forget_s", 0), ("history", 0), ("history", 2.5), ("history", True), ("width", 0), ("height", "480"),
    ("tentative_seen", 0), ("gate_m", 0.0), ("gate_mps", -1.0), ("gate_mps", None), ("reidentify", "yes"),
    ("reidentify", 1), ("inherit_target", None), ("position_weight", -0.1), ("position_weight", math.nan),
    ("position_weight", False), ("merge_hold_s", 0), ("merge_growth", 1.0), ("merge_growth", 0.5),
    ("reidentify_m", 0), ("reidentify_threshold", -1), ("reidentify_s", "1"), ("reenter_s", 0), ("reenter_s", math.inf),
    ("continue_pieces", "yes"), ("continue_pieces", None), ("join_pieces", 1), ("reidentify_depth_weight", -0.1),
    ("reidentify_depth_weight", math.inf),
])
def test_tracking_params_refuse_bad_values_naming_the_field(name, value):
    with pytest.raises(ValueError, match=name):
        TrackingParams.from_mapping({name: value})


# --- re-identification and inheritance guards -----------------------------------------------------
def _passer_takes_the_place_of(overlap_s: float) -> tuple[int, int, list[int]]:
    """Object A stands still; B walks up beside it, seen together with it for 0.5 s; then A's
    cluster is gone and B's cluster is where A was. Returns (A's id, B's id, the ids of the last
    frame)."""
    tracker = Tracker(TrackingParams(reidentify_overlap_s=overlap_s, reidentify_s=1.0))
    a_box, t = (300, 100, 360, 400), T0
    for _ in range(60):
        a_id = tracker.update([obs(a_box, 2.4)], t).ids[0]
        t += FRAME
    b_box = (150, 100, 210, 400)
    for _ in range(15):  # both seen for 0.5 s
        ids = tracker.update([obs(a_box, 2.4), obs(b_box, 2.3)], t).ids
        b_id = ids[1]
        b_box = shifted(b_box, dx=3)
        t += FRAME
    assert a_id != b_id
    # A is hidden now; B walks on, its cluster close enough to A's (box, shape, 3-D) to be taken for A
    last = tracker.update([obs(b_box, 2.3)], t).ids
    return a_id, b_id, last


def test_reidentification_never_folds_two_objects_seen_together():
    a_id, b_id, last = _passer_takes_the_place_of(0.2)
    assert last == [b_id]
    a_id, b_id, last = _passer_takes_the_place_of(100.0)  # without the guard the passer becomes A
    assert last == [a_id]


def test_the_target_follows_a_covering_cluster_only_soon_after_the_selection():
    head, body = (300, 100, 340, 150), (285, 150, 355, 400)
    tracker = Tracker(TrackingParams(inherit_s=2.0, share_pieces=False, absorb_pieces=False))
    t = T0
    for _ in range(10):
        head_id, body_id = tracker.update([obs(head, 2.0, ellipse_mask()), obs(body, 2.05)], t).ids
        t += FRAME
    tracker.select_track(head_id)
    for _ in range(75):  # 2.5 s later
        tracker.update([obs(head, 2.0, ellipse_mask()), obs(body, 2.05)], t)
        t += FRAME
    frame = tracker.update([obs((285, 100, 355, 400), 2.05)], t)
    assert frame.ids == [body_id] and frame.target == head_id  # not inherited: too long after


# --- re-acquisition of the target --------------------------------------------------------------------
WHOLE, HAND = (300, 100, 380, 440), (330, 250, 350, 280)


def _target_shrinks_to_its_legs(reacquire: bool, beside: bool = False, moved: int = 4) -> tuple[int, list[int], Tracker]:
    """A person (selected) with a hand inside their box as a second track; then their upper body
    disappears behind something, frame by frame, until only the legs show (their track lives on in
    that piece); then a whole body appears where they stood. Without ``beside`` it is theirs, come
    back on a track of its own; with ``beside``, it is another person, seen next to the target
    (outside its box) from the start, who walked over. Returns the target's first track id, the
    last frame's ids and the tracker."""
    # (no inheritance: the whole body covering the legs soon after the selection would be followed
    # that way; re-acquisition is what is under test)
    tracker = Tracker(TrackingParams(reacquire=reacquire, inherit_target=False))
    other = (100, 100, 180, 440)
    t = T0
    for k in range(20):
        frame = [obs(WHOLE, 2.5, ellipse_mask()), obs(HAND, 2.4)] + ([obs(other, 2.5, ellipse_mask())] if beside else [])
        ids = tracker.update(frame, t).ids
        if k == 10:
            tracker.select_track(ids[0])
        t += FRAME
    person = ids[0]
    for k in range(1, 16):  # the upper body goes, 20 px a frame
        frame = [obs((300, 100 + 20 * k, 380, 440), 2.5)]
        if beside:
            other = shifted(other, dx=13 if k <= 10 else 0)  # to 70 px beside where the target stood
            frame.append(obs(other, 2.5, ellipse_mask()))
        assert tracker.update(frame, t).ids[0] == person
        t += FRAME
    comer = shifted(WHOLE, dx=moved) if not beside else other
    for _ in range(3):
        last = tracker.update([obs((300, 400, 380, 440), 2.5), obs(comer, 2.5, ellipse_mask())], t).ids
        t += FRAME
    return person, last, tracker


def test_the_target_is_reacquired_on_the_track_its_whole_body_came_back_on(monkeypatch):
    # the body coming back beside the legs that kept the track is folded into it (ON_PIECE)...
    person, last, tracker = _target_shrinks_to_its_legs(True)
    assert last == [person, person] and tracker.target == person and tracker.reacquired == 0
    # ...but when re-identification cannot tell, re-acquisition finds the body's new track (the legs,
    # inside the body's box at its depth and in its lower part, would otherwise share its object, or
    # the body take theirs: re-acquisition alone)
    monkeypatch.setattr(tracking, "ON_PIECE", 0.0)
    monkeypatch.setattr(tracking, "ENCLOSING_AREA", math.inf)
    monkeypatch.setattr(tracking, "BEHIND_ACROSS", math.inf)
    monkeypatch.setattr(tracking, "RIVAL_OVERLAP", math.inf)  # (the body would take the legs' object)
    person, last, tracker = _target_shrinks_to_its_legs(True)
    assert last[0] == person and last[1] != person  # the legs keep the old track; the body has a new one
    assert tracker.target == last[1] and tracker.reacquired == 1
    assert tracker.target_json()["position_m"][2] == pytest.approx(2.5)
    person, last, tracker = _target_shrinks_to_its_legs(False)
    assert tracker.target == person  # the paper's tracker stays on the legs
    # back 120 px (0.6 m) to the side of where it was hidden: what must match is size and shape
    person, last, tracker = _target_shrinks_to_its_legs(True, moved=120)
    assert last[1] != person and tracker.target == last[1]


def test_reacquisition_reaches_at_most_reacquire_max_m_however_long_the_target_was_away():
    left, right = (10, 100, 90, 440), (550, 100, 630, 440)  # 2.57 m apart at 2.5 m

    def run(**params) -> tuple[int, int, Tracker]:
        tracker = Tracker(TrackingParams(**params))
        t = T0
        for k in range(20):
            person = tracker.update([obs(left, 2.5, ellipse_mask())], t).ids[0]
            if k == 10:
                tracker.select_track(person)
            t += FRAME
        t += 4 * TICKS_PER_S  # out of view for 4 s: the reach would be 0.5 + 1.5 · 4 = 6.5 m
        comer = tracker.update([obs(right, 2.5, ellipse_mask())], t).ids[0]  # someone just like them
        return person, comer, tracker
    person, comer, tracker = run()
    assert comer != person and tracker.target == person and tracker.reacquired == 0
    person, comer, tracker = run(reacquire_max_m=10.0)
    assert tracker.target == comer != person and tracker.reacquired == 1


def test_the_target_is_never_reacquired_on_someone_seen_beside_it(monkeypatch):
    monkeypatch.setattr(tracking, "ON_PIECE", 0.0)  # re-identification out of the way: re-acquisition alone
    person, last, tracker = _target_shrinks_to_its_legs(True, beside=True)
    assert last[0] == person and last[1] != person
    assert tracker.target == person and tracker.reacquired == 0
    # the same comer, never seen beside the target, fits well enough to be taken for it
    tracker = Tracker(TrackingParams())
    t = T0
    for k in range(20):
        ids = tracker.update([obs(WHOLE, 2.5, ellipse_mask())], t).ids
        if k == 10:
            tracker.select_track(ids[0])
        t += FRAME
    for k in range(1, 16):
        tracker.update([obs((300, 100 + 20 * k, 380, 440), 2.5)], t)
        t += FRAME
    last = tracker.update([obs((300, 400, 380, 440), 2.5), obs((230, 100, 310, 440), 2.5, ellipse_mask())], t).ids
    assert tracker.target == last[1] != ids[0]


def test_pieces_of_one_stacked_by_an_occluder_are_folded_back_together():
    """A person cut in two by an occluder (one piece keeps their track, the other starts another,
    stacked above or below it at their depth) for 0.5 s; then the piece that kept the track is hidden
    and the other piece grows back into the whole person: its track is folded into the person's,
    since pieces stacked one above the other were never seen side by side. (With
    ``continue_pieces`` the lower piece would keep the person's object from the start.)"""
    tracker = Tracker(TrackingParams(continue_pieces=False))
    upper, lower = (300, 100, 380, 260), (300, 270, 380, 440)
    t = T0
    for _ in range(20):
        person = tracker.update([obs(WHOLE, 2.5, ellipse_mask())], t).ids[0]
        t += FRAME
    for _ in range(15):
        ids = tracker.update([obs(upper, 2.5, ellipse_mask()), obs(lower, 2.55, ellipse_mask())], t).ids
        t += FRAME
    assert person in ids and len(set(ids)) == 2
    kept_upper = ids[0] == person
    piece = ids[1] if kept_upper else ids[0]
    for k in range(1, 8):  # the other piece grows back into the whole person; the person's piece is gone
        box = (300, 270 - 24 * k, 380, 440) if kept_upper else (300, 100, 380, 260 + 26 * k)
        last = tracker.update([obs(box, 2.52, ellipse_mask())], t).ids
        t += FRAME
    assert last == [person] and piece not in tracker.live_tracks()
    assert tracker.reidentified >= 1


def test_a_track_that_jumped_to_another_thing_loses_what_was_seen_of_the_old_one():
    """A box beside the target (so its track may never become the target) is hidden for a moment;
    its track then comes back on a cluster 0.55 m deeper — another thing. From then on that track
    counts as never seen beside the target; back where it was, it would still count."""
    def hide_then_show(depth: float) -> tuple[int, list[int], Tracker]:
        tracker = Tracker()
        crate, t = (500, 300, 560, 380), T0
        for k in range(20):
            target, box = tracker.update([obs(WHOLE, 2.5, ellipse_mask()), obs(crate, 3.0)], t).ids
            if k == 5:
                tracker.select_track(target)
            t += FRAME
        assert tracker._objects[box].apart
        for _ in range(6):  # both hidden (the target's own view would mark it again)
            tracker.update([], t)
            t += FRAME
        return box, tracker.update([obs(crate, depth)], t).ids, tracker

    box, ids, tracker = hide_then_show(3.05)
    assert ids == [box] and tracker._objects[box].apart
    box, ids, tracker = hide_then_show(3.55)
    assert ids == [box] and not tracker._objects[box].apart


# --- pieces coming off, people walking out and back in -----------------------------------------------
def test_a_piece_coming_off_keeps_its_object():
    """A person's legs come off their torso, 0.33 m deeper than it (too far apart in depth to count as
    stacked pieces of one thing) but each within 0.3 m of the whole of the frame before: the legs
    keep the person's object (``continue_pieces``); without the rule they start another."""
    def run(on: bool) -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(continue_pieces=on, reidentify=False))
        first = _walk_in(tracker, (200, 100, 300, 400), z=2.15)
        upper, lower = obs((200, 100, 300, 250), 2.0), obs((205, 255, 295, 400), 2.33)
        return first, tracker.update([upper, lower], T0 + 5 * FRAME).ids
    first, ids = run(True)
    assert ids == [first, first]
    first, ids = run(False)
    assert ids[0] == first and ids[1] != first
    # (two halves side by side, two people who stood as one and part, do not continue it:
    # test_the_two_sides_of_a_person_a_passer_cuts_in_two_share_their_object)


def _walking_out(k: int) -> tuple[int, int, int, int]:
    """Frame k of someone walking out at the left border: their box shrinking against it."""
    x1 = 200 - 8 * k
    return (max(0, x1 - 90), 100, x1, 400)


def _leave_and_return(params: TrackingParams, back_box, back_z: float = 2.0, away_s: float = 5.0,
                      select: bool = False) -> tuple[int, list[int], Tracker]:
    """Someone walks out at the left border (their box shrinking against it), stays out for
    ``away_s`` and a cluster comes in at ``back_box``, ``back_z``."""
    tracker = Tracker(params)
    t = T0
    for k in range(20):
        person = tracker.update([obs(_walking_out(k), 2.0)], t).ids[0]
        if select and k == 3:
            tracker.select_track(person)
        t += FRAME
    t += int(away_s * TICKS_PER_S)
    tracker.update([], t - FRAME)
    return person, tracker.update([obs(back_box, back_z)], t).ids, tracker


def test_someone_who_walked_out_at_a_border_is_known_again_when_they_come_back_in_there():
    params = TrackingParams(forget_s=2.0, reenter_s=30.0)
    back = (0, 100, 45, 400)
    person, ids, tracker = _leave_and_return(params, back)
    assert ids == [person] and tracker.reidentified == 1
    # the target that walked out is the target again when it comes back
    person, ids, tracker = _leave_and_return(params, back, select=True)
    assert ids == [person] and tracker.target == person
    # not without reenter_s, nor after it, nor at the other border, nor at another depth
    for kwargs in ({"params": TrackingParams(forget_s=2.0, reenter_s=None)},
                   {"params": TrackingParams(forget_s=2.0, reenter_s=4.0)},
                   {"params": params, "back_box": (595, 100, 640, 400)},
                   {"params": params, "back_z": 3.5}):
        kwargs = {"back_box": back, **kwargs}
        person, ids, tracker = _leave_and_return(**kwargs)
        assert ids != [person], kwargs
        assert tracker.target is None


def test_a_cluster_coming_in_beside_someone_at_the_border_is_not_taken_for_who_walked_out_there():
    """What comes in at the border right beside a cluster already there at its depth (someone
    standing at the border all along) is a piece of that one, not someone back."""
    tracker = Tracker(TrackingParams(forget_s=2.0, reenter_s=30.0, share_pieces=False, continue_pieces=False))
    other, t = obs((0, 30, 30, 95), 2.1), T0
    for k in range(20):
        person, first = tracker.update([obs(_walking_out(k), 2.0), other], t).ids
        t += FRAME
    for _ in range(5 * 30):
        assert tracker.update([other], t).ids == [first]
        t += FRAME
    ids = tracker.update([other, obs((0, 100, 45, 400), 2.0)], t).ids
    assert ids[0] == first and person not in ids


def test_someone_coming_back_in_at_the_border_in_two_pieces_one_above_the_other_is_known_again():
    """Five seconds after someone walked out at the left border, their shoulder and their legs
    come back in there as two clusters at their depth, one above the other (``chase`` seed 28,
    frame 770: the passer, cut by their own arm): both are them. A cluster at the border beside
    someone there is not alone there (the test above); one above the other, the two are one
    person's pieces."""
    tracker = Tracker(TrackingParams(forget_s=2.0, reenter_s=30.0))
    t = T0
    for k in range(20):
        person = tracker.update([obs(_walking_out(k), 2.0)], t).ids[0]
        t += FRAME
    t += 5 * TICKS_PER_S
    tracker.update([], t - FRAME)
    shoulder, legs = obs((0, 100, 10, 220), 2.02, ellipse_mask()), obs((0, 270, 60, 480), 1.99)
    assert tracker.update([shoulder, legs], t).ids == [person, person]


def test_pieces_walking_out_together_come_back_as_the_one_seen_most(monkeypatch):
    """A person walks out with their legs on a track of their own (started as they left); only the
    person's track waits for them, so coming back legs first they are the person again."""
    def run() -> tuple[int, int, list[int]]:
        tracker = Tracker(TrackingParams(forget_s=2.0, reenter_s=30.0, share_pieces=False, continue_pieces=False,
                                         tentative_seen=5))  # (the legs, seen 6 times, are no passing fragment)
        t = T0
        for k in range(20):
            person = tracker.update([obs(_walking_out(k), 2.0)], t).ids[0]
            t += FRAME
        for _ in range(6):  # leaving: torso and legs apart
            ids = tracker.update([obs((0, 100, 25, 250), 2.0), obs((0, 300, 40, 400), 2.4)], t).ids
            t += FRAME
        legs = ids[1]
        assert person != legs and ids[0] == person
        t += 5 * TICKS_PER_S
        tracker.update([], t - FRAME)
        return person, legs, tracker.update([obs((0, 300, 40, 400), 2.4)], t).ids
    person, legs, ids = run()
    assert ids == [person]
    monkeypatch.setattr(Tracker, "_depart", lambda self, obj, side: self._departed.__setitem__(obj.id, (obj, side)))
    person, legs, ids = run()
    assert ids == [legs]  # both waiting: the legs' own track fits best


def test_new_pieces_stacked_one_above_the_other_both_fold_into_who_they_are():
    """Someone hidden for a second comes out cut in two by a low occluder: two new objects, one
    above the other. Both are the person again; two halves side by side would be one person and
    something else."""
    def run(pieces) -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(share_pieces=False, continue_pieces=False, absorb_pieces=False))
        first = _walk_in(tracker, (200, 100, 300, 400), frames=15)
        t = T0 + 15 * FRAME
        for _ in range(30):
            tracker.update([], t)
            t += FRAME
        return first, tracker.update([obs(b) for b in pieces], t).ids
    first, ids = run([(215, 100, 315, 240), (215, 250, 315, 400)])
    assert ids == [first, first]
    first, ids = run([(215, 100, 262, 400), (268, 100, 315, 400)])
    assert first in ids and len(set(ids)) == 2


def test_reidentification_looks_along_the_floor_where_someone_walked_on_to():
    """Someone walks right at 1 m/s and, before they are hidden, a low box hides their legs: their
    visible part rises. Where they walked on to is along the floor, not up in the air."""
    tracker = Tracker(TrackingParams(share_pieces=False, absorb_pieces=False, continue_pieces=False))
    box = (100, 100, 160, 400)
    for k in range(15):
        bottom = 400 - max(0, k - 7) * 18  # the legs going behind the box in the last frames
        x0, y0, x1, _ = shifted(box, round(4.4 * k))
        first = tracker.update([obs((x0, y0, x1, bottom), 4.0, x_m=-1.5 + k / 30)], T0 + k * FRAME).ids[0]
    occluder = obs((300, 0, 340, 480), 1.5)
    out = 14 + 25
    tracker.update([occluder], T0 + (out - 1) * FRAME)
    x0, y0, x1, y1 = shifted(box, round(4.4 * out))
    ids = tracker.update([obs((x0, y0, x1, y1), 4.0, x_m=-1.5 + out / 30), occluder], T0 + out * FRAME).ids
    assert ids[0] == first


def test_a_piece_inside_a_persons_box_at_about_their_depth_is_not_someone_beside_them(monkeypatch):
    """A small cluster inside a person's box, 0.35 m behind them (their far arm through a gap), seen
    with them for 0.5 s, is a part of them: when the person's cluster is gone and that piece is all
    there is, it is folded into the person. Seen beside them for as long, it would be someone else."""
    def run() -> tuple[int, list[int]]:
        return _piece_seen_with_a_person(obs((230, 200, 260, 280), 2.85), obs((222, 180, 268, 300), 2.6),
                                         share_pieces=False, continue_pieces=False, absorb_pieces=False)
    first, ids = run()
    assert ids == [first]
    monkeypatch.setattr(tracking, "_enclosed", lambda observations: np.zeros((len(observations),) * 2, bool))
    first, ids = run()
    assert ids != [first]


def _piece_seen_with_a_person(piece: Observation, alone: Observation, **params: Any) -> tuple[int, list[int]]:
    """A person at 2.5 m seen alone for 20 frames, then with ``piece`` (its own object) for 15;
    then only ``alone``. Returns the person's id and the ids of that last frame."""
    tracker = Tracker(TrackingParams(**params))
    person, t = (200, 100, 300, 400), T0
    for _ in range(20):
        first = tracker.update([obs(person, 2.5)], t).ids[0]
        t += FRAME
    for _ in range(15):
        ids = tracker.update([obs(person, 2.5), piece], t).ids
        t += FRAME
    assert ids[0] == first and ids[1] != first
    return first, tracker.update([alone], t).ids


def test_a_trailing_leg_behind_a_persons_body_is_not_someone_beside_them():
    """A leg 0.2 m behind a person's body, overlapping it across by more than half its width and
    down by all its height, seen with them for 0.5 s on an object of its own, is a part of them:
    when the body's cluster is gone and the leg is all there is, it is folded into the person. A
    cluster overlapping them across by under half its width is someone beside them."""
    def run(leg: tuple[int, int, int, int]) -> tuple[int, list[int]]:
        return _piece_seen_with_a_person(obs(leg, 2.7), obs(shifted(leg, dx=5, dy=-10), 2.65), share_pieces=False,
                                         continue_pieces=False, absorb_pieces=False, join_pieces=False)
    first, ids = run((170, 260, 240, 400))  # 40 of its 70 px across inside the body's columns
    assert ids == [first]
    first, ids = run((140, 260, 225, 400))  # 25 of 85
    assert ids != [first]


def test_legs_coming_out_below_an_occluder_are_the_person_seen_whole_before():
    """A person seen whole, hidden for a moment, then only their legs: the legs' 3-D centroid is
    0.9 m below the whole's (beyond ``reidentify_m``), but they lie within the rows the person filled,
    so their height says nothing of where the person is; they are folded into the person. Legs
    reaching 30 px below those rows are something else."""
    def run(legs: tuple[int, int, int, int]) -> tuple[int, list[int]]:
        tracker = Tracker()
        (first,), t = _seen_then_hidden(tracker, [obs((300, 40, 360, 440), 3.0)], seen=20, hidden=3)
        return first, tracker.update([obs(legs, 3.05)], t).ids
    first, ids = run((305, 360, 355, 440))
    assert ids == [first]
    first, ids = run((305, 360, 355, 470))
    assert ids != [first]


def test_of_two_overlapping_clusters_wanting_one_object_the_larger_takes_it():
    """A person seen as their lower part; then a leg piece fitting that view best and their upper
    part overlapping 60 % of the leg's box: the upper part, the larger, keeps the person's id. Overlapping the leg's box by a tenth, the larger is beside it, and the better fit wins."""
    def run(large: tuple[int, int, int, int]) -> tuple[int, list[int]]:
        tracker = Tracker()
        t = T0
        for _ in range(20):
            first = tracker.update([obs((300, 200, 330, 400), 3.0)], t).ids[0]
            t += FRAME
        return first, tracker.update([obs((300, 240, 320, 400), 3.0), obs(large, 3.0)], t).ids
    first, ids = run((308, 100, 345, 400))  # (too little across for a trailing leg: BEHIND_ACROSS)
    assert ids[1] == first
    first, ids = run((318, 100, 350, 400))
    assert ids[0] == first and ids[1] != first


def test_someone_who_walked_behind_a_nearer_cluster_is_known_on_its_other_side():
    """A person stands for 0.7 s beside a nearer passer, is hidden for a second, and comes out on the
    passer's other side, 1.3 m from where they were seen: they may have walked behind the passer, and
    they keep their id. With the passer standing elsewhere, nothing hid them on the way: someone new.
    Hidden for a tenth of a second, they could not have gone round: someone new too."""
    def run(passer: tuple[int, int, int, int], hidden: int = 30) -> tuple[int, list[int]]:
        tracker = Tracker()
        t = T0
        for _ in range(20):
            first = tracker.update([obs((160, 100, 200, 400), 4.0), obs(passer, 1.8)], t).ids[0]
            t += FRAME
        for _ in range(hidden):
            tracker.update([obs(passer, 1.8)], t)
            t += FRAME
        return first, tracker.update([obs((330, 100, 370, 400), 4.0), obs(passer, 1.8)], t).ids
    first, ids = run((200, 0, 330, 480))
    assert ids[0] == first
    first, ids = run((420, 0, 550, 480))
    assert ids[0] != first
    first, ids = run((200, 0, 330, 480), hidden=3)
    assert ids[0] != first


def test_a_trailing_leg_reaching_up_to_the_hip_shares_the_object_of_a_body_with_its_head_apart():
    """A person's head and body are two clusters on one object; a leg 0.2 m behind reaches up to
    where the body piece begins, above that piece's upper quarter but below the person's: measured on
    the person (head to feet), it is in their lower part and shares their object. Without the head
    piece it reaches into the body's upper quarter and is someone else."""
    legs = np.zeros((MASK_SIZE, MASK_SIZE), bool)
    legs[:, :7] = legs[:, 25:] = True

    def run(head: bool) -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(match_threshold=0.15))  # (the leg fits no view: unmatched)
        person = [obs((361, 191, 407, 342), 4.75)] + ([obs((370, 158, 390, 188), 4.75)] if head else [])
        t = T0
        for _ in range(20):
            ids = tracker.update(person, t).ids
            t += FRAME
        assert len(set(ids)) == 1
        return ids[0], tracker.update([*person, obs((333, 225, 405, 338), 4.95, legs)], t).ids
    first, ids = run(head=True)
    assert ids == [first] * 3
    first, ids = run(head=False)
    assert ids[0] == first and ids[1] != first


def test_what_comes_back_whole_is_the_established_object_not_the_young_fragment_it_fits_best():
    """A person hidden behind someone shows first a fragment (a new, young object, seen beside them
    for a third of a second, so it is not folded into them), then both are hidden, then the person
    comes out whole, nearer the fragment's box than their own. Both fit; the established person
    takes them back, not the fragment."""
    tracker = Tracker(TrackingParams(match_threshold=0.3, share_pieces=False, continue_pieces=False,
                                     absorb_pieces=False))
    person, fragment, t = (200, 100, 300, 400), (330, 100, 400, 400), T0
    for _ in range(20):
        first = tracker.update([obs(person, 4.0)], t).ids[0]
        t += FRAME
    for _ in range(10):
        ids = tracker.update([obs(person, 4.0), obs(fragment, 4.0)], t).ids
        t += FRAME
    assert ids[0] == first and ids[1] != first
    young = ids[1]
    for _ in range(5):
        tracker.update([], t)
        t += FRAME
    whole = obs((290, 100, 380, 400), 4.0)
    # the whole fits the fragment's box far better (0.07 against 0.21) and both within reidentify_m
    assert tracker.update([whole], t).ids == [first]
    assert young in tracker.live_tracks()


def test_reidentification_tells_a_person_from_the_wall_patch_behind_them_by_depth(monkeypatch):
    """Two objects unseen for a second: a person 4.9 m away and a patch of wall 5.4 m away (seen
    between someone's legs). A new cluster 4.95 m away has almost the wall patch's box; the
    person's box is further off (0.25 against 0.02), but the wall is half a metre behind it."""
    def run(weight: float) -> tuple[int, int, list[int]]:
        tracker = Tracker(TrackingParams(reidentify_depth_weight=weight, share_pieces=False, continue_pieces=False,
                                         absorb_pieces=False))
        (person, wall), t = _seen_then_hidden(tracker, [obs((350, 150, 410, 400), 4.9), obs((380, 250, 420, 330), 5.4)],
                                              seen=20, hidden=30)
        return person, wall, tracker.update([obs((378, 245, 422, 335), 4.95)], t).ids
    person, wall, ids = run(1.0)
    assert ids == [person]
    person, wall, ids = run(0.0)  # the wall is beyond REIDENTIFY_DEPTH_M of the cluster: the weight does not matter
    assert ids == [person]
    monkeypatch.setattr(tracking, "REIDENTIFY_DEPTH_M", math.inf)
    person, wall, ids = run(1.0)
    assert ids == [person]
    person, wall, ids = run(0.0)
    assert ids == [wall]


def test_the_first_sliver_of_someone_coming_back_in_where_they_walked_out_is_them():
    """One second after someone walked out at the left border, an arm comes in there at about their
    depth: nothing like any view of them, but the only one who walked out there. At 0.8 m from their
    depth, or with two who walked out there, it is someone new."""
    arm = (0, 380, 15, 440)  # (a hand low at the border: re-identification alone does not take it)
    params = TrackingParams()
    person, ids, tracker = _leave_and_return(params, arm, back_z=2.3, away_s=1.0)
    assert ids == [person]
    person, ids, tracker = _leave_and_return(params, arm, back_z=2.8, away_s=1.0)
    assert ids != [person]
    # two walked out there: no telling which (a low threshold: only the rule could take the hand)
    tracker = Tracker(TrackingParams(reidentify_threshold=0.2))
    t = T0
    for k in range(20):
        box = _walking_out(k)
        pair = tracker.update([obs(box, 2.0), obs(shifted(box, 0, 30), 2.2)], t).ids
        t += FRAME
    assert len(set(pair)) == 2
    t += TICKS_PER_S
    tracker.update([], t - FRAME)
    assert tracker.update([obs(arm, 2.1)], t).ids[0] not in pair


def test_a_part_coming_off_continues_inside_the_box_around_the_objects_pieces(monkeypatch):
    """A person in two stacked pieces; next frame the upper piece keeps them and the rest is one new
    cluster reaching up beside it (an arm hanging by the legs: a third of the shorter one's height
    overlaps the upper piece). It lies inside the box around both pieces of the frame before, though
    in neither piece alone (74 % of it in the lower one): it keeps the person's object. Counting
    only overlaps up to a quarter as above or below, it would be someone beside them."""
    def run() -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(reidentify=False))
        first = _walk_in(tracker, (200, 100, 300, 400))
        assert tracker.update([obs((200, 100, 300, 250)), obs((202, 252, 300, 400))], T0 + 5 * FRAME).ids == [first, first]
        return first, tracker.update([obs((200, 100, 300, 250)), obs((205, 200, 295, 400))], T0 + 6 * FRAME).ids
    first, ids = run()
    assert ids == [first, first]
    monkeypatch.setattr(tracking, "CONTINUE_OVERLAP", 0.25)
    first, ids = run()
    assert ids[0] == first and ids[1] != first


def test_of_two_clusters_fitting_someone_who_comes_back_the_whole_takes_them_not_the_piece(monkeypatch):
    """A person seen whole, then only their legs (someone in front of them), then hidden for a second.
    They come out as two new clusters side by side at their depth (a low match threshold: neither
    matches them directly): the legs, which fit the last views best, and the larger rest of them,
    which fits the whole views. The larger takes the person's id; by score alone the legs would."""
    def run() -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(match_threshold=0.3, share_pieces=False, continue_pieces=False,
                                         absorb_pieces=False))
        t = T0
        for _ in range(10):
            person = tracker.update([obs((200, 100, 300, 400), 3.9)], t).ids[0]
            t += FRAME
        for k in range(1, 11):  # the person in front hides all but their legs
            assert tracker.update([obs((200 + 5 * k, 100 + 20 * k, 300, 400), 3.9)], t).ids == [person]
            t += FRAME
        for _ in range(30):
            tracker.update([], t)
            t += FRAME
        return person, tracker.update([obs((290, 300, 340, 400), 3.9), obs((150, 100, 248, 400), 3.9)], t).ids
    person, ids = run()
    assert ids[1] == person and ids[0] != person
    monkeypatch.setattr(tracking, "_whole_first", lambda order, observations: order)
    person, ids = run()
    assert ids[0] == person


def test_reidentification_does_not_take_someone_0_44_m_behind_a_hidden_box_for_it(monkeypatch):
    """A crate hidden for a third of a second (a passer in front of it); a person's legs come out
    0.44 m behind it with a box not far from the crate's (0.23 of the diagonal): beyond
    ``REIDENTIFY_DEPTH_M``, they are someone else whatever the depth weight; 0.24 m behind, they
    would be the crate. Without that limit, at 1.25 per metre of depth difference they are someone
    else; at 1.0 they fold into the crate."""
    def run(weight: float, z: float = 3.8) -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(reidentify_depth_weight=weight, share_pieces=False, continue_pieces=False,
                                         absorb_pieces=False))
        (crate,), t = _seen_then_hidden(tracker, [obs((0, 307, 63, 388), 3.36)], seen=20, hidden=10)
        return crate, tracker.update([obs((40, 200, 100, 388), z)], t).ids
    for weight in (1.25, 1.0, 0.0):
        crate, ids = run(weight)
        assert ids != [crate]
    crate, ids = run(1.25, z=3.6)
    assert ids == [crate]
    monkeypatch.setattr(tracking, "REIDENTIFY_DEPTH_M", math.inf)
    crate, ids = run(1.25)
    assert ids != [crate]
    crate, ids = run(1.0)
    assert ids == [crate]


def test_two_objects_seen_touching_one_above_the_other_are_joined_into_the_older():
    """A person's legs, cut from their torso by an occluder's edge, start an object of their own (no
    sharing or continuing here). Touching the torso's piece at its depth, they are a piece of the
    person: the person's id takes them. 36 px below the torso (a crate below a person coming in)
    or after the two were seen side by side for half a second (50 px apart across, more than a
    quarter of the narrower one's width), they stay apart."""
    def run(legs, join: bool = True, beside_first: bool = False) -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(share_pieces=False, continue_pieces=False, join_pieces=join))
        t = T0
        for _ in range(10):
            person = tracker.update([obs((200, 100, 300, 400))], t).ids[0]
            t += FRAME
        if beside_first:
            for _ in range(15):
                tracker.update([obs((200, 100, 300, 250)), obs(shifted(legs, 145), 2.05, ellipse_mask())], t)
                t += FRAME
        return person, tracker.update([obs((200, 100, 300, 250)), obs(legs, 2.05, ellipse_mask())], t).ids
    person, ids = run((205, 254, 295, 400))
    assert ids == [person, person]
    person, ids = run((205, 254, 295, 400), join=False)
    assert ids[0] == person and ids[1] != person
    person, ids = run((205, 286, 295, 400))
    assert ids[0] == person and ids[1] != person
    person, ids = run((205, 254, 295, 400), beside_first=True)
    assert ids[0] == person and ids[1] != person


def test_pieces_a_nearer_cluster_bridges_join_once_the_older_is_established():
    """A person's torso and legs at one depth, 60 px apart, the gap covered by a passer's arm 1 m
    nearer: the legs' object joins the person's. Without the arm over the gap (a crate below a
    person), with what covers the gap behind them (the wall seen between), or while the person's
    object is itself new (pieces of someone coming out from behind the passer, whose whole may
    still be an older track's), they stay apart."""
    def run(arm: bool, frames: int, arm_z: float = 2.0) -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(share_pieces=False, continue_pieces=False))
        t = T0
        for _ in range(frames):
            person = tracker.update([obs((200, 100, 300, 400), 3.0)], t).ids[0]
            t += FRAME
        passer = [obs((150, 225, 350, 295), arm_z, ellipse_mask())] if arm else []
        return person, tracker.update([obs((200, 100, 300, 230), 3.0), obs((205, 290, 295, 400), 3.05, ellipse_mask()),
                                       *passer], t).ids
    person, ids = run(arm=True, frames=40)  # 1.3 s: established
    assert ids[:2] == [person, person] and ids[2] != person
    person, ids = run(arm=False, frames=40)
    assert ids[0] == person and ids[1] != person
    person, ids = run(arm=True, frames=40, arm_z=5.0)
    assert ids[0] == person and ids[1] != person
    person, ids = run(arm=True, frames=10)
    assert ids[0] == person and ids[1] != person


def test_a_piece_born_inside_a_persons_box_across_a_passer_joins_them():
    """A passer 1 m nearer walks in front of an established person (``chase`` seed 38, frame 437):
    the person's right side keeps their object, and their left side, a new object, joins it: the
    two are on either side of the passer, at one depth, and the new one was first seen inside the
    box the person had the frame before. Someone first seen beside that box (coming out from behind
    the passer on the far side), or with nothing nearer between the two, stays apart."""
    def run(left_x0: int, passer: bool = True) -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(share_pieces=False, continue_pieces=False))
        t = T0
        for _ in range(40):  # 1.3 s: established
            person = tracker.update([obs((200, 100, 300, 400), 3.0)], t).ids[0]
            t += FRAME
        left = obs((left_x0, 130, left_x0 + 35, 300), 3.05, ellipse_mask())
        front = [obs((left_x0 + 35, 0, 275, 480), 2.0, ellipse_mask())] if passer else []
        return person, tracker.update([obs((275, 100, 300, 400), 3.0), left, *front], t).ids
    person, ids = run(200)
    assert ids[:2] == [person, person] and ids[-1] != person
    person, ids = run(150)  # first seen beside the box: someone else
    assert ids[0] == person and ids[1] != person
    person, ids = run(200, passer=False)
    assert ids[0] == person and ids[1] != person


def test_a_sliver_beside_the_legs_below_it_is_still_stacked_on_them(monkeypatch):
    """A passer's slanting edge leaves the target's torso as a 16 px sliver whose columns the legs
    below it do not share (``chase`` seed 15, frame 1764, boxes as seen): bridged by the passer,
    the legs join the target's object at once. Counted as stacked only with a share of the width
    in common (SHARE_ACROSS 0.25, as before), and not as the two sides of the passer either
    (``SPLIT_BORN_INSIDE``), the two pieces are two objects; so are they with the sliver 40 px aside
    (more than a quarter of its width away)."""
    def run(sliver_dx: int = 0) -> tuple[int, list[int]]:
        tracker = Tracker(TrackingParams(share_pieces=False, continue_pieces=False))
        t = T0
        for _ in range(40):  # 1.3 s: established
            person = tracker.update([obs((529, 147, 591, 411), 3.0)], t).ids[0]
            t += FRAME
        return person, tracker.update([obs(shifted((569, 150, 585, 244), dx=sliver_dx), 3.16),
                                       obs((530, 339, 569, 402), 3.13, ellipse_mask()),
                                       obs((379, 0, 640, 480), 1.75, ellipse_mask())], t).ids
    person, ids = run()
    assert ids[:2] == [person, person] and ids[2] != person
    person, ids = run(sliver_dx=40)
    assert ids[1] != ids[0]
    monkeypatch.setattr(tracking, "SHARE_ACROSS", 0.25)
    monkeypatch.setattr(tracking, "SPLIT_BORN_INSIDE", math.inf)  # nor as the two sides of the passer
    person, ids = run()
    assert ids[0] != ids[1]


def test_a_thing_seen_still_does_not_walk_off_while_hidden():
    """A crate seen for 3 s without moving, then hidden for half a second: the legs of someone
    0.55 m behind it and a little aside, with the crate's box shape, are not the crate (its gate has
    grown at STILL_MPS, to 0.43 m). The same thing seen walking there keeps the walker's allowance
    (gate_mps: 1.37 m by then) and takes them. (The gate alone: no position term, no
    re-identification.)"""
    crate = (100, 300, 160, 380)

    def run(walked: bool) -> tuple[int, int]:
        tracker = Tracker(TrackingParams(position_weight=0.0, reidentify=False))
        t = T0
        for k in range(90):
            box = shifted(crate, dx=k - 89) if walked else crate  # 89 px ≈ 0.56 m at 3.3 m
            first = tracker.update([obs(box, 3.3)], t).ids[0]
            t += FRAME
        t += 15 * FRAME  # hidden by a passer (seen elsewhere, not here)
        legs = obs(shifted(crate, dx=30), 3.85)
        assert 0.44 < math.dist(legs.centroid_m, obs(crate, 3.3).centroid_m) < 1.3
        return first, tracker.update([legs], t).ids[0]
    first, legs = run(walked=False)
    assert legs != first
    first, legs = run(walked=True)
    assert legs == first


# --- bookkeeping the matching relies on -----------------------------------------------------------
def _table_from(appearances) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.array([a.bbox for a in appearances]).reshape(-1, 4), np.array([a.centroid for a in appearances]).reshape(-1, 3),
            np.array([a.timestamp for a in appearances], dtype=np.int64))


def test_an_objects_appearance_arrays_follow_its_history_past_its_length_and_through_a_fold():
    """Matching reads each object's boxes, centroids and times from arrays kept beside its
    appearances: they must stay the same as the appearances when the oldest drop out and when a
    younger object's appearances are folded in."""
    tracker = Tracker(TrackingParams(history=5, reidentify=False, join_pieces=False))
    t = T0
    for k in range(12):  # one walker, 12 frames: the oldest 7 appearances drop out
        tracker.update([obs(shifted((100, 120, 180, 400), dx=2 * k))], t)
        t += FRAME
    (walker,) = tracker._objects.values()
    assert len(walker.appearances) == 5
    for got, want in zip(walker.table(), _table_from(walker.appearances)):
        assert np.array_equal(got, want)
    other = tracker._objects[tracker.update([obs((400, 120, 480, 400), 3.0)], t).ids[0]]
    assert other is not walker
    tracker._fold(other, walker)
    assert walker.appearances[-1].bbox[0] == 400
    for got, want in zip(walker.table(), _table_from(walker.appearances)):
        assert np.array_equal(got, want)


def test_the_targets_model_size_is_that_of_its_current_views():
    """The model's size and box sides are kept until its views change: over a target walking,
    growing, reselected and cleared, they equal what its views give afresh."""
    tracker = Tracker()
    t = T0
    checked = 0
    for k in range(80):
        height = 280 + (k % 40)  # the box grows and shrinks: views come and go
        tracker.update([obs((100 + k, 120, 180 + k, 120 + height)), obs((400, 100, 470, 380), 3.5)], t)
        t += FRAME
        if k == 2:
            tracker.select_pixel(140, 250)
        if k == 50:
            tracker.select_none()
        if k == 52:
            tracker.select_pixel(140 + k, 250)
        if tracker._views:
            size, sides = tracker._model()
            views = list(tracker._views)
            assert size == float(np.percentile([v.area * v.centroid[2] ** 2 for v in views], 90))
            assert np.array_equal(sides, np.array([[v.bbox[2] - v.bbox[0], v.bbox[3] - v.bbox[1]] for v in views]))
            checked += 1
    assert checked > 60


def test_a_patch_inside_a_much_larger_clusters_box_at_its_depth_shares_its_track(monkeypatch):
    """A patch of wall seen between someone's legs (the person hidden) is a piece of the wall: it
    shares the wall's track. A piece of someone 0.5 m in front of the wall is not, nor a cluster
    not much smaller than the one around it; without the rule the patch is a new object."""
    wall, patch = (0, 0, 640, 330), (310, 270, 330, 330)

    def run(patch_z: float, patch_box=patch) -> tuple[int, int]:
        tracker = Tracker()
        t = T0
        for _ in range(10):
            wall_id = tracker.update([obs(wall, 5.4)], t).ids[0]
            t += FRAME
        ids = tracker.update([obs(wall, 5.4), obs(patch_box, patch_z)], t).ids
        assert ids[0] == wall_id
        return wall_id, ids[1]
    wall_id, patch_id = run(5.45)
    assert patch_id == wall_id
    wall_id, patch_id = run(4.9)
    assert patch_id != wall_id
    wall_id, patch_id = run(5.45, (100, 0, 540, 330))  # 2/3 of the wall's width: not a patch of it
    assert patch_id != wall_id
    monkeypatch.setattr(tracking, "ENCLOSING_AREA", math.inf)
    wall_id, patch_id = run(5.45)
    assert patch_id != wall_id


def test_legs_beside_a_cabinet_their_upper_body_merged_with_keep_their_track(monkeypatch):
    """Someone stands beside a cabinet at about its depth; their upper body runs together with it,
    and the cluster of both holds their legs' box. The legs keep the person's track, because they lie
    outside the cabinet's box of the frame before; they took the cabinet's when the larger cluster's
    box alone decided (``chase`` seed 56, frame 707)."""
    cabinet, upper, legs = (540, 218, 629, 347), (505, 154, 530, 250), (505, 250, 539, 343)
    thin = np.zeros((MASK_SIZE, MASK_SIZE), bool)
    thin[:, 8:24] = True  # a leg's silhouette: half its box

    def run() -> tuple[int, int, list[int]]:
        tracker = Tracker()
        t = T0
        for _ in range(30):
            ids = tracker.update([obs(cabinet, 4.67), obs(upper, 4.77, thin), obs(legs, 4.8, thin)], t).ids
            t += FRAME
        cabinet_id, person_id = ids[0], ids[2]
        assert ids[1] == person_id != cabinet_id
        merged = tracker.update([obs((510, 154, 629, 347), 4.67), obs((507, 190, 539, 343), 4.76, thin)], t).ids
        return cabinet_id, person_id, merged
    cabinet_id, person_id, merged = run()
    assert merged == [cabinet_id, person_id]
    monkeypatch.setattr(Tracker, "_boxes_before", lambda self: {})
    cabinet_id, person_id, merged = run()
    assert merged == [cabinet_id, cabinet_id]


def test_someone_coming_out_in_two_halves_after_being_hidden_is_known_again(monkeypatch):
    """Someone's legs are tracked; they vanish behind another person, and their upper body comes out
    first, on a new object (too far from the legs' last view to match it). In the next frame the
    legs come back under it, overlapping it by more than half their height: the new half joins the
    legs' object (``chase`` seed 59, frames 1506–1507). It stays apart when it had been in view for
    longer than ``ALIGNED_NEW_S``, and with the rule off."""
    legs, upper = (153, 300, 209, 420), (150, 160, 212, 370)  # centres 0.87 m apart: no re-identification

    def run(upper_alone: int) -> tuple[int, list[int]]:
        tracker = Tracker()
        t = T0
        for _ in range(20):
            legs_id = tracker.update([obs(legs, 4.77)], t).ids[0]
            t += FRAME
        for _ in range(2):
            tracker.update([], t)
            t += FRAME
        for _ in range(upper_alone):
            new_id = tracker.update([obs(upper, 4.87)], t).ids[0]
            assert new_id != legs_id
            t += FRAME
        return legs_id, tracker.update([obs(upper, 4.87), obs(legs, 4.77)], t).ids
    legs_id, ids = run(upper_alone=1)
    assert ids == [legs_id, legs_id]
    legs_id, ids = run(upper_alone=5)
    assert ids[1] == legs_id != ids[0]
    monkeypatch.setattr(tracking, "ALIGNED_NEW_S", -1.0)
    legs_id, ids = run(upper_alone=1)
    assert ids[1] == legs_id != ids[0]


def test_a_trailing_leg_behind_the_body_shares_its_track(monkeypatch):
    """A leg a stride sets behind the body, overlapping the body's lower part at about its depth,
    shares the body's track; so does a body coming up above legs that kept the track. A piece
    0.5 m behind, one beside the body, one level with its top, or one with the rule off does not."""
    body = (300, 150, 340, 340)

    def run(piece, piece_z: float, first=body, first_z: float = 4.75) -> tuple[int, int]:
        tracker = Tracker()
        t = T0
        for _ in range(10):
            first_id = tracker.update([obs(first, first_z)], t).ids[0]
            t += FRAME
        ids = tracker.update([obs(first, first_z), obs(piece, piece_z)], t).ids
        assert ids[0] == first_id
        return first_id, ids[1]
    leg = (295, 235, 355, 338)
    assert len(set(run(leg, 4.93))) == 1
    assert len(set(run(leg, 5.3))) == 2
    assert len(set(run((345, 235, 400, 338), 4.93))) == 2  # beside
    assert len(set(run((295, 150, 355, 250), 4.93))) == 2  # level with the body's top
    legs = (300, 260, 340, 340)
    assert len(set(run((298, 150, 345, 310), 4.8, first=legs, first_z=4.75))) == 1
    monkeypatch.setattr(tracking, "BEHIND_ACROSS", math.inf)
    assert len(set(run(leg, 4.93))) == 2
