"""The service's pure parts: work parking, reordering, control request validation."""

from __future__ import annotations

import json

import pytest

from kinect_service.messages import RequestError, parse_codec, parse_led, parse_mode, parse_tilt
from kinect_service.reorder import ReorderWindow
from kinect_service.work import PER_WORKER, WorkQueue, parse_work_parameters


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Query:
    def __init__(self, name: str) -> None:
        self.name, self.dropped = name, False

    def drop(self) -> None:
        self.dropped = True


def test_work_goes_to_the_longest_waiting_live_request():
    clock = Clock()
    q = WorkQueue(clock)
    a, b, c = Query("a"), Query("b"), Query("c")
    q.park(a, "g/a", 1000)
    clock.t += 0.1
    q.park(b, "g/b", 50)
    clock.t += 0.1
    q.park(c, "g/c", 1000)
    clock.t += 0.01
    assert q.take().query is a  # oldest first
    assert q.take().query is c  # b's deadline (50 ms) passed: dropped on the way
    assert b.dropped and q.expired == 1
    assert q.take() is None


def test_a_worker_that_leaves_loses_its_parked_requests():
    q = WorkQueue(Clock())
    a1, b1 = Query("a1"), Query("b1")
    q.park(a1, "g/a", 1000)
    q.park(b1, "g/b", 1000)
    assert q.forget("g/a") == 1 and a1.dropped
    assert q.take().query is b1


def test_a_worker_holds_at_most_a_few_requests():
    q = WorkQueue(Clock())
    queries = [Query(str(i)) for i in range(PER_WORKER + 2)]
    for query in queries:
        q.park(query, "g/a", 1000)
    assert q.waiting() == PER_WORKER
    assert all(query.dropped for query in queries[:2])


def test_purge_drops_expired_requests_so_workers_ask_again():
    clock = Clock()
    q = WorkQueue(clock)
    old, new = Query("old"), Query("new")
    q.park(old, "g/a", 10)
    q.park(new, "g/b", 10_000)
    clock.t += 1
    q.purge()
    assert old.dropped and not new.dropped and q.waiting() == 1


def test_work_parameters():
    assert parse_work_parameters({"worker": "clusters/pc1-42", "deadline_ms": "250"}) == ("clusters/pc1-42", 250)
    assert parse_work_parameters({}) == ("anonymous", 1000)
    assert parse_work_parameters({"deadline_ms": "nonsense"}) == ("anonymous", 1000)
    assert parse_work_parameters({"deadline_ms": "999999"})[1] == 60_000


def test_reorder_releases_in_order_and_drops_late_results():
    clock = Clock()
    w = ReorderWindow(window=4, max_wait_s=0.5, clock=clock)
    assert w.push(1, "r1") == []
    assert w.push(2, "r2") == ["r1", "r2"]
    assert w.push(4, "r4") == []  # 3 is missing: wait
    assert w.push(3, "r3") == ["r3", "r4"]
    assert w.push(2, "again") == [] and w.late == 1
    assert w.push(6, "r6") == []
    clock.t += 0.6  # 5 never comes
    assert w.due() == ["r6"] and w.skipped == 1


def test_reorder_window_bounds_the_wait_by_size():
    w = ReorderWindow(window=2, max_wait_s=10, clock=Clock())
    w.push(1, 1)
    w.push(2, 2)
    assert w.push(5, 5) == []
    assert w.push(6, 6) == []
    assert w.push(7, 7) == [5, 6, 7]  # three waiting > window of 2: give up on 3 and 4
    assert w.skipped == 2


@pytest.mark.parametrize(
    ("parse", "payload", "field"),
    [
        (parse_tilt, {"degrees": 40}, "degrees"),
        (parse_tilt, {"degrees": "10"}, "degrees"),
        (parse_tilt, {"degrees": True}, "degrees"),
        (parse_tilt, {}, "degrees"),
        (parse_tilt, {"degrees": 5, "speed": 1}, "speed"),
        (parse_tilt, {"v": 2, "degrees": 5}, "v"),
        (parse_led, {"color": "purple"}, "color"),
        (parse_mode, {"depth": "12bit"}, "depth"),
        (parse_mode, {"ir": "yes"}, "ir"),
        (parse_mode, {}, "depth"),
    ],
)
def test_bad_requests_name_the_field(parse, payload, field):
    with pytest.raises(RequestError) as err:
        parse(json.dumps(payload).encode())
    assert err.value.field == field
    assert err.value.payload()["v"] == 1 and err.value.payload()["error"]


def test_good_requests_and_not_json():
    assert parse_tilt(b'{"degrees": 10}') == 10.0
    assert parse_tilt(b'{"v": 1, "degrees": -5.5}') == -5.5
    assert parse_led(b'{"color": "red"}') == "red"
    assert parse_mode(b'{"ir": true}').ir is True
    assert parse_codec(b'{"depth": "png16"}', {"depth": ["png16", "raw"], "ir": ["raw"]}) == {"depth": "png16"}
    with pytest.raises(RequestError, match="not JSON"):
        parse_tilt(b"tilt please")
    with pytest.raises(RequestError, match="JSON object"):
        parse_tilt(b"[1, 2]")


def test_zenoh_configs_keep_a_files_endpoints_unless_told_otherwise(tmp_path):
    import json as _json

    from kinect_service.zenoh_setup import DEFAULT_ENDPOINT, ZenohOptions, client_config, service_config

    def get(config, key):
        return _json.loads(config.get_json(key))

    assert get(service_config(ZenohOptions()), "listen/endpoints") == [DEFAULT_ENDPOINT]
    assert get(client_config(ZenohOptions()), "connect/endpoints") == [DEFAULT_ENDPOINT]
    assert get(service_config(ZenohOptions()), "scouting/multicast/enabled") is False
    assert get(service_config(ZenohOptions()), "transport/shared_memory/enabled") is False
    with_file = tmp_path / "z.json5"
    with_file.write_text('{ listen: { endpoints: ["tcp/127.0.0.1:9999"] }, connect: { endpoints: ["tcp/127.0.0.1:9998"] } }')
    assert get(service_config(ZenohOptions(config_file=str(with_file))), "listen/endpoints") == ["tcp/127.0.0.1:9999"]
    assert get(client_config(ZenohOptions(config_file=str(with_file))), "connect/endpoints") == ["tcp/127.0.0.1:9998"]
    assert get(service_config(ZenohOptions(listen=("tcp/127.0.0.1:1",), config_file=str(with_file))),
               "listen/endpoints") == ["tcp/127.0.0.1:1"]
    empty = tmp_path / "empty.json5"
    empty.write_text("{}")
    assert get(service_config(ZenohOptions(config_file=str(empty))), "listen/endpoints") == [DEFAULT_ENDPOINT]
