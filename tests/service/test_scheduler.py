"""Schedules: cron parsing, one firing per slot with two schedulers, a missed slot fires
once, and the /v1/schedules API."""

from __future__ import annotations

import threading
from datetime import UTC, datetime

import pytest

from migrations.runner import apply_all
from service.cron import CronError, next_after, next_run
from service.queue.manager import JobManager
from service.scheduler import Scheduler
from service.store import Store

T0 = datetime(2026, 12, 14, 10, 7, 30, tzinfo=UTC).timestamp()


@pytest.mark.parametrize(
    ("expr", "after", "expected"),
    [
        ("*/15 * * * *", "2026-12-14T10:07:30", "2026-12-14T10:15:00"),
        ("0 3 * * *", "2026-12-14T03:00:00", "2026-12-15T03:00:00"),
        ("30 2 * * 0", "2026-12-14T10:00:00", "2026-12-20T02:30:00"),  # Sunday
        ("0 0 29 2 *", "2026-12-14T10:00:00", "2028-02-29T00:00:00"),
        ("0 0 13 * 5", "2026-12-14T10:00:00", "2026-12-18T00:00:00"),  # Friday or the 13th
        ("5-10/5 1,2 * * *", "2026-12-14T01:07:00", "2026-12-14T01:10:00"),
        ("0 0 * * 7", "2026-12-14T10:00:00", "2026-12-20T00:00:00"),  # 7 is Sunday too
        ("0 3 * * mon", "2026-12-14T10:00:00", "2026-12-21T03:00:00"),  # names
    ],
)
def test_cron_next_after(expr, after, expected):
    t = datetime.fromisoformat(after).replace(tzinfo=UTC)
    assert next_after(expr, t) == datetime.fromisoformat(expected).replace(tzinfo=UTC)


@pytest.mark.parametrize(
    ("expr", "word"),
    [("* * * *", "5 fields"), ("61 * * * *", "minute"), ("* 24 * * *", "hour"),
     ("* * 0 * *", "day"), ("* * * 13 *", "month"), ("* * * * x", "weekday"),
     ("*/0 * * * *", "minute"), ("0 0 31 2 *", "day"), ("* * * * * *", "5 fields")],
)  # fmt: skip
def test_bad_cron_says_what_is_wrong(expr, word):
    with pytest.raises(CronError, match=word):
        next_after(expr, datetime(2026, 1, 1, tzinfo=UTC))


def test_interval_next_run():
    assert next_run(None, 60, T0) == T0 + 60
    with pytest.raises(CronError):
        next_run(None, None, T0)


class Clock:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def make_schedule(store: Store, **fields) -> int:
    store.maps.touch("m")
    store.db["segments"].update_one({"_id": "f:0"}, {"$set": {"map_id": "m"}}, upsert=True)
    doc = {"name": "nightly", "kind": "recluster", "params": {"map_id": "m"}, "cron": "",
           "interval_s": 0.0, "enabled": 1, **fields}  # fmt: skip
    return store.schedules.create(doc)


def recluster_jobs(db) -> list[dict]:
    return list(db["jobs"].find({"kind": "recluster"}))


def test_two_schedulers_fire_each_slot_once(wire_db):
    store = Store(wire_db)
    sid = make_schedule(store, cron="*/5 * * * *", next_run_at=T0 - 1)
    clock = Clock(T0)
    a = Scheduler(Store(wire_db), JobManager(wire_db), owner="a", clock=clock)
    b = Scheduler(Store(wire_db), JobManager(wire_db), owner="b", clock=clock)
    for _ in range(6):  # six 5-minute slots, both schedulers ticking at each
        for s in (a, b, a, b):
            s.tick()
        clock.t += 300
    jobs = recluster_jobs(wire_db)
    assert len(jobs) == 6
    assert len(list(wire_db["clusterings"].find({}))) == 6  # each firing made one version
    assert store.schedules.get(sid).runs == 6


def test_the_leader_queues_one_compact_job_a_slot(wire_db):
    """Retention: the ``compact`` job every compact_interval_s, once a slot however many
    schedulers tick; none when the interval is 0."""
    apply_all(wire_db)
    clock = Clock(T0)
    a = Scheduler(
        Store(wire_db), JobManager(wire_db), owner="a", clock=clock, compact_interval_s=60
    )
    b = Scheduler(
        Store(wire_db), JobManager(wire_db), owner="b", clock=clock, compact_interval_s=60
    )
    off = Scheduler(Store(wire_db), JobManager(wire_db), owner="a", clock=clock)
    for _ in range(3):
        for s in (a, b, a, off):
            s.tick()
        clock.t += 60
    jobs = sorted(d["_id"] for d in wire_db["jobs"].find({"kind": "compact"}))
    assert jobs == [f"compact-{int(T0 // 60) + i}" for i in range(3)]


def test_concurrent_schedulers_that_both_think_they_lead_still_fire_once(wire_db, monkeypatch):
    store = Store(wire_db)
    make_schedule(store, interval_s=3600.0, next_run_at=T0 - 1)
    schedulers = [Scheduler(Store(wire_db), JobManager(wire_db), owner=f"s{i}",
                            clock=Clock(T0)) for i in range(4)]  # fmt: skip
    for s in schedulers:  # no leader lease: only the compare-and-set protects the slot
        monkeypatch.setattr(s.store.locks, "try_acquire", lambda *a, **k: True)
    barrier = threading.Barrier(len(schedulers))

    def go(s):
        barrier.wait()
        s.tick()

    threads = [threading.Thread(target=go, args=(s,)) for s in schedulers]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(recluster_jobs(wire_db)) == 1


def test_a_missed_slot_fires_once_after_downtime(wire_db):
    store = Store(wire_db)
    sid = make_schedule(store, interval_s=60.0, next_run_at=T0 - 3600)  # 60 slots missed
    clock = Clock(T0)
    s = Scheduler(store, JobManager(wire_db), owner="a", clock=clock)
    assert len(s.tick()) == 1
    assert s.tick() == []
    assert store.schedules.get(sid).next_run_at == T0 + 60
    clock.t += 61
    assert len(s.tick()) == 1


def test_disabled_schedules_and_leader_lease(wire_db):
    store = Store(wire_db)
    make_schedule(store, interval_s=60.0, next_run_at=T0 - 1, enabled=0)
    a = Scheduler(store, JobManager(wire_db), owner="a", clock=Clock(T0))
    assert a.tick() == []
    make_schedule(store, interval_s=60.0, next_run_at=T0 - 1)
    b = Scheduler(Store(wire_db), JobManager(wire_db), owner="b", clock=Clock(T0))
    assert b.tick() == []  # "a" holds the lease (taken at its first tick)
    assert len(a.tick()) == 1


def test_schedules_api(api):
    h = api.headers("admin")
    base = {"name": "nightly graph", "kind": "recluster", "params": {"map_id": "m"},
            "cron": "0 3 * * *"}  # fmt: skip
    r = api.http.post("/v1/schedules", headers=api.headers("operator"), json=base)
    assert r.status_code == 403
    for bad, field in [
        ({**base, "cron": "0 25 * * *"}, "cron"),
        ({**base, "interval_s": 60}, None),
        ({k: v for k, v in base.items() if k != "cron"}, None),
        ({**base, "kind": "process_frame"}, None),
        ({**base, "params": {}}, "params.map_id"),
        ({**base, "params": {"map_id": "m", "algorithm": "nope"}}, "params"),
    ]:
        r = api.http.post("/v1/schedules", headers=h, json=bad)
        assert r.status_code == 422, (bad, r.text)
        if field:
            assert r.json()["error"]["field"] == field
    r = api.http.post("/v1/schedules", headers=h, json=base)
    assert r.status_code == 201, r.text
    created = r.json()
    first = datetime.fromisoformat(created["next_run_at"].replace("Z", "+00:00"))
    assert first == next_after("0 3 * * *", datetime.now(UTC))
    sid = created["schedule_id"]
    r = api.http.patch(
        f"/v1/schedules/{sid}", headers=h, json={"interval_s": 600, "enabled": False}
    )
    assert r.status_code == 200 and r.json()["interval_s"] == 600 and not r.json()["enabled"]
    listed = api.http.get("/v1/schedules", headers=h).json()["data"]
    assert [s["schedule_id"] for s in listed] == [sid]
    assert api.http.delete(f"/v1/schedules/{sid}", headers=h).status_code == 204
    assert api.http.get(f"/v1/schedules/{sid}", headers=h).status_code == 404
