"""The emulated laser scans the Kinect emulator's worlds: laser and depth agree about the people."""

from __future__ import annotations

import math

import laser_driver
import numpy as np
import pytest
from laser_driver.emulator import KinectWorld, SimpleRoom, load_laser_scene
from laser_driver.emulator.world import Primitives, cast

worlds = pytest.importorskip("kinect_driver.emulator.scene")


def world_points(scan, emu, pose):
    """A driver scan's valid points in the scene's world frame, from the robot pose and the mount."""
    mx, my, _, myaw = emu.mount
    rx, ry, ryaw = pose
    yaw = math.radians(ryaw)
    ox, oy = rx + math.cos(yaw) * mx - math.sin(yaw) * my, ry + math.sin(yaw) * mx + math.cos(yaw) * my
    a = scan.angles_rad.astype(np.float64) + yaw + math.radians(myaw)
    r = scan.ranges_m.astype(np.float64)
    return np.stack([ox + r * np.cos(a), oy + r * np.sin(a)], axis=1)


def test_laser_and_depth_agree_where_the_walker_is(make_emu):
    emu = make_emu("walk", seed=1)
    world = worlds.load_scene("walk", seed=1)
    from kinect_driver.emulator.scene.geometry import camera_pose

    walker = next(oid for oid, kind, item in world.spec.objects if kind == "person")
    wanted = {10, 20, 25}        # scene times 1.04, 2.04, 2.54 s: the walker crosses 3 m ahead
    found = {}
    with laser_driver.open(emu.port) as laser, laser.scans(overflow="block") as stream:
        while len(found) < len(wanted):
            scan = stream.read(2.0)
            index = emu.index_of(scan.timestamp_ms)
            if index in wanted:
                found[index] = scan
    for index, scan in found.items():
        ids = emu.truth(index)[laser.params.amin : laser.params.amax + 1]
        mine = (ids == walker) & scan.valid
        assert mine.sum() >= 5, index
        laser_xy = world_points(scan, emu, emu.robot_pose)[mine].mean(axis=0)
        # the same instant in the depth stream: frame k shows t = k / 30; scan n is measured at
        # (n + AFRT / ARES) * 0.1 s, when the beam passes the front
        t = (index + 384 / 1024) * 0.1
        k = round(t * 30)
        truth = world.truth(k)
        person = truth.object(walker)
        pose = camera_pose(world.spec.sensor, world.initial_sensor)
        shins = [(np.asarray(person.joints[f"{s}_knee"]) + np.asarray(person.joints[f"{s}_foot"])) / 2
                 for s in ("left", "right")]
        world_shins = [pose.rotation.T @ p + pose.position for p in shins]
        depth_xy = np.mean(world_shins, axis=0)[:2]
        assert np.hypot(*(laser_xy - depth_xy)) < 0.15, (index, laser_xy, depth_xy)
        assert person.pixels > 0        # and the Kinect sees the walker in that frame


def test_the_walls_of_a_kinect_world_are_where_the_scene_file_puts_them():
    scene = load_laser_scene("walk", 1)
    assert isinstance(scene, KinectWorld) and scene.mount == (0.12, 0.0, 0.25, 0.0)
    prims = scene.primitives(40.0, 0.25)       # t = 40 s: the walker is away from the centre line
    dist, ids = cast((0.12, 0.0, 0.25), np.array([[1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [-1.0, 0.0]]), prims)
    names = {oid: item.name for oid, _, item in scene.world.spec.objects}
    hit = [names.get(int(i)) for i in ids]
    assert hit[1:] == ["left_wall", "right_wall", "rear_wall"]
    assert dist[1:].tolist() == pytest.approx([3.4, 3.4, 0.72])


def test_robot_pose_moves_the_scan(make_emu):
    emu = make_emu("laser_room", seed=2)
    with laser_driver.open(emu.port) as laser:
        before = laser.scan_once()
        emu.set_robot_pose(1.0, 0.0, 90.0)       # 1 m ahead, turned to face the left wall (y = 2.5 m)
        after = laser.scan_once()
    ahead = np.argmin(np.abs(before.angles_rad))
    assert np.nanmedian(before.ranges_m[ahead - 40 : ahead - 20]) == pytest.approx(4.88, abs=0.15)
    assert np.nanmedian(after.ranges_m[ahead - 3 : ahead + 4]) == pytest.approx(2.5 - 0.12, abs=0.1)
    with pytest.raises(ValueError):
        emu.set_robot_pose(float("nan"), 0, 0)


def test_the_simple_room_needs_no_kinect_and_its_person_walks():
    room = SimpleRoom()
    fan = np.linspace(-2.1, 2.1, 700)
    rays = np.stack([np.cos(fan), np.sin(fan)], axis=1)
    for t in (1.0, 2.0, 3.0, 5.0):
        x, y, _, _ = room.person(t)
        dist, ids = cast((0.12, 0.0, 0.25), rays, room.primitives(t, 0.25))
        legs = ids == 6                                        # the person: object 6
        assert legs.sum() >= 4
        hits = np.stack([0.12 + dist[legs] * rays[legs, 0], dist[legs] * rays[legs, 1]], axis=1)
        assert np.hypot(*(hits.mean(axis=0) - (x, y))) < 0.3
    dist, ids = cast((0.12, 0.0, 2.0), rays[350:351], room.primitives(0.0, 2.0))   # above the legs
    assert int(ids[0]) == 2 and dist[0] == pytest.approx(4.88, abs=0.01)


def test_capsule_intersection_is_exact():
    prims = Primitives(np.zeros((0, 4)), np.zeros(0, np.int32), np.zeros(3), np.array([[2.0, 0.0, 0.0]]),
                       np.array([[2.0, 0.0, 1.0]]), np.array([0.1]), np.array([2], np.int32))
    dist, ids = cast((0.0, 0.0, 0.5), np.array([[1.0, 0.0], [math.cos(0.04), math.sin(0.04)], [0.0, 1.0]]), prims)
    assert dist[0] == pytest.approx(1.9) and ids[0] == 2
    # grazing: the ray passes 2 m * sin(0.04) = 8 cm from the axis, inside the 10 cm radius
    assert dist[1] == pytest.approx(2 * math.cos(0.04) - math.sqrt(0.1**2 - (2 * math.sin(0.04)) ** 2))
    assert np.isinf(dist[2]) and ids[2] == 0
    # above the capsule's end sphere: a miss
    dist, _ = cast((0.0, 0.0, 1.2), np.array([[1.0, 0.0]]), prims)
    assert np.isinf(dist[0])


def test_the_scene_clock_can_be_lined_up_with_a_kinect_stream():
    from laser_driver.emulator.models import MODELS
    from laser_driver.emulator.sensor import Faults, SensorCore

    scene = load_laser_scene("walk", 1)
    plain = SensorCore(MODELS["URG-04LX-UG01"], scene, 1, "H1", 0, Faults())
    later = SensorCore(MODELS["URG-04LX-UG01"], scene, 1, "H1", 0, Faults(), scene_offset_s=1.0)
    assert later.scene_time(0) == pytest.approx(plain.scene_time(10))
    a, b = later.measure(0, scene.robot)[1], plain.measure(10, scene.robot)[1]
    both = (a > 0) & (b > 0)                  # (a random dropout differs with the scan index)
    assert both.sum() > 600 and np.array_equal(a[both], b[both])
