"""The Python client's job waiting, against a scripted transport."""

from __future__ import annotations

import httpx
import pytest

from api.client import Client


def _job(job_id: str, state: str) -> dict[str, object]:
    stamp = "2026-12-15T10:00:00Z"
    return {
        "job_id": job_id,
        "kind": "process_frame",
        "state": state,
        "params": {},
        "priority": 0,
        "attempts": 1,
        "max_attempts": 3,
        "created_at": stamp,
        "run_at": stamp,
    }


def _scripted(states: dict[str, list[str]], asked: list[str]) -> httpx.MockTransport:
    """Each job answers the next state of its script on each request (the last one stays)."""

    def handle(request: httpx.Request) -> httpx.Response:
        job_id = request.url.path.rsplit("/", 1)[-1]
        asked.append(job_id)
        script = states[job_id]
        state = script.pop(0) if len(script) > 1 else script[0]
        return httpx.Response(200, json=_job(job_id, state))

    return httpx.MockTransport(handle)


def test_waiting_asks_only_after_the_oldest_unfinished_job_each_round():
    asked: list[str] = []
    states = {"a": ["queued", "running", "done"], "b": ["done"], "c": ["dead"]}
    finished: list[str] = []
    with Client("http://ow", transport=_scripted(states, asked)) as client:
        jobs = client.wait_for_jobs(
            ["a", "b", "a", "c"], poll_s=0.001, on_finished=lambda j: finished.append(j.job_id)
        )
    assert [j.job_id for j in jobs] == ["a", "b", "c"]  # once each, in the order given
    assert [j.state.value for j in jobs] == ["done", "done", "dead"]
    assert asked == ["a", "a", "a", "b", "c"]  # b and c are not asked while a is pending
    assert finished == ["a", "b", "c"]


def test_waiting_gives_up_after_the_timeout_saying_how_many_are_left():
    asked: list[str] = []
    states = {"a": ["done"], "b": ["running"], "c": ["done"]}
    with Client("http://ow", transport=_scripted(states, asked)) as client:
        with pytest.raises(TimeoutError, match="2 jobs unfinished"):
            client.wait_for_jobs(["a", "b", "c"], timeout_s=0.05, poll_s=0.01)
    assert set(asked) == {"a", "b"}
