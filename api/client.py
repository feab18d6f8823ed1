"""Python client of the objectworld HTTP API, used by the demo, the simulator and the tests.

from api.client import Client
with Client("http://127.0.0.1:8000", api_key="ow_...") as client:
    accepted = client.post_frame(meta, color_png, depth_png)
    client.wait_for_jobs([accepted.job_id])
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar
from urllib.parse import quote

import httpx
from pydantic import BaseModel

from models.clustering import (
    ClusteringAccepted,
    ClusteringPublic,
    LabelPublic,
    LabelsStored,
    ParameterSetPublic,
    SweepAccepted,
)
from models.frames import FrameAccepted, FrameMeta, FramePublic
from models.jobs import JobPublic, JobState
from models.keys import ApiKeyCreated, ApiKeyPublic, Role
from models.schedules import SchedulePublic
from models.world import (
    ChangesPublic,
    ClassPublic,
    FeatureEventsPublic,
    InstancePublic,
    LastSeen,
    MapPublic,
    MapSettings,
    ObjectsAtPublic,
    PlanePublic,
    RegionPublic,
    SegmentPublic,
    Sighting,
)

M = TypeVar("M", bound=BaseModel)

DEFAULT_URL = "http://127.0.0.1:8000"
FINISHED = {JobState.DONE, JobState.DEAD, JobState.CANCELLED}


class ApiError(Exception):
    """An error answer of the API, with its status, code, message and field."""

    def __init__(self, status: int, code: str, message: str, field: str | None = None) -> None:
        super().__init__(f"{status} {code}: {message}" + (f" (field {field})" if field else ""))
        self.status = status
        self.code = code
        self.message = message
        self.field = field


T = TypeVar("T")


def _wait_in_order(
    ids: Iterable[str],
    fetch: Callable[[str], T],
    finished: Callable[[T], bool],
    what: str,
    timeout_s: float,
    poll_s: float,
    on_finished: Callable[[T], None] | None,
) -> list[T]:
    """Fetch each id in the order given until ``finished``, a round stopping at the first
    one not finished (``Client.wait_for_jobs`` says why); TimeoutError after ``timeout_s``."""
    order = list(dict.fromkeys(ids))
    done: list[T] = []
    deadline = time.monotonic() + timeout_s
    while len(done) < len(order):
        item = fetch(order[len(done)])
        if finished(item):
            done.append(item)
            if on_finished:
                on_finished(item)
            continue
        if time.monotonic() > deadline:
            raise TimeoutError(f"{len(order) - len(done)} {what} after {timeout_s} s")
        time.sleep(poll_s)
    return done


class Client:
    """Typed methods for ingest and every query. Retries 429 answers after Retry-After."""

    def __init__(
        self,
        base_url: str = DEFAULT_URL,
        api_key: str | None = None,
        *,
        timeout_s: float = 30.0,
        max_429_retries: int = 20,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        headers = {"X-API-Key": api_key} if api_key else {}
        self._http = httpx.Client(
            base_url=base_url.rstrip("/"), headers=headers, timeout=timeout_s, transport=transport
        )
        self.max_429_retries = max_429_retries

    # -- plumbing ----------------------------------------------------------------------------
    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """Send a request; raise ApiError on an error answer (after retrying 429s, and
        503s that say when to retry: the database away for a moment)."""
        for attempt in range(self.max_429_retries + 1):
            response = self._http.request(method, path, **kwargs)
            again = response.status_code == 429 or (
                response.status_code == 503 and "Retry-After" in response.headers
            )
            if not again or attempt == self.max_429_retries:
                break
            time.sleep(float(response.headers.get("Retry-After", "1")))
        if response.status_code >= 400:
            raise _error(response)
        return response

    def _get(self, path: str, model: type[M], **params: Any) -> M:
        clean = {k: v for k, v in params.items() if v is not None}
        return model.model_validate(self.request("GET", path, params=clean).json())

    def _pages(self, path: str, **params: Any) -> Iterator[dict[str, Any]]:
        cursor = None
        while True:
            query = {k: v for k, v in {**params, "cursor": cursor}.items() if v is not None}
            page = self.request("GET", path, params=query).json()
            yield from page["data"]
            cursor = page.get("next_cursor")
            if not cursor:
                return

    # -- ingest ------------------------------------------------------------------------------
    def post_frame(
        self, meta: FrameMeta | dict[str, Any], color: bytes, depth: bytes
    ) -> FrameAccepted:
        """POST one frame (multipart ``meta`` JSON + ``color`` + ``depth``)."""
        if isinstance(meta, FrameMeta):
            meta_json = meta.model_dump_json(exclude_none=True)
        else:
            meta_json = json.dumps(meta)
        color_type = "image/jpeg" if color.startswith(b"\xff\xd8") else "image/png"
        files = {
            "color": ("color", color, color_type),
            "depth": ("depth.png", depth, "image/png"),
        }
        response = self.request("POST", "/v1/frames", data={"meta": meta_json}, files=files)
        return FrameAccepted.model_validate(response.json())

    # -- frames and jobs ---------------------------------------------------------------------
    def get_frame(self, frame_id: str) -> FramePublic:
        return self._get(f"/v1/frames/{frame_id}", FramePublic)

    def wait_for_frames(
        self,
        frame_ids: Iterable[str],
        *,
        timeout_s: float = 3600.0,
        poll_s: float = 0.5,
        on_finished: Callable[[FramePublic], None] | None = None,
    ) -> list[FramePublic]:
        """Poll until every frame is processed, failed or cancelled (a robot key may: it
        reads its own frames); in order, each round stopping at the first one pending, as
        ``wait_for_jobs``."""
        return _wait_in_order(
            frame_ids, self.get_frame,
            lambda f: f.state.value in ("processed", "failed", "cancelled"),
            "frames not processed", timeout_s, poll_s, on_finished,
        )  # fmt: skip

    def get_frame_color(self, frame_id: str) -> bytes:
        return self.request("GET", f"/v1/frames/{frame_id}/color").content

    def get_frame_depth(self, frame_id: str) -> bytes:
        return self.request("GET", f"/v1/frames/{frame_id}/depth").content

    def list_frames(
        self, *, map_id: str | None = None, state: str | None = None
    ) -> list[FramePublic]:
        return [
            FramePublic.model_validate(d)
            for d in self._pages("/v1/frames", map_id=map_id, state=state, limit=500)
        ]

    def get_job(self, job_id: str) -> JobPublic:
        return self._get(f"/v1/jobs/{job_id}", JobPublic)

    def list_jobs(self, *, state: str | None = None, kind: str | None = None) -> list[JobPublic]:
        return [
            JobPublic.model_validate(d)
            for d in self._pages("/v1/jobs", state=state, kind=kind, limit=500)
        ]

    def wait_for_jobs(
        self,
        job_ids: Iterable[str],
        *,
        timeout_s: float = 300.0,
        poll_s: float = 0.25,
        on_finished: Callable[[JobPublic], None] | None = None,
    ) -> list[JobPublic]:
        """Poll until every job is finished (done, dead or cancelled); TimeoutError otherwise.

        Jobs are asked after in the order given, and each round stops at the first one not
        finished: jobs finish about in the order they were queued, and asking after every
        pending job each round (192 after an office patrol) kept the API and the database
        busy on the cores the workers need. ``on_finished`` is called with each finished
        job, in that order (a progress bar)."""
        return _wait_in_order(
            job_ids, self.get_job, lambda j: j.state in FINISHED, "jobs unfinished",
            timeout_s, poll_s, on_finished,
        )  # fmt: skip

    def wait_idle(self, *, timeout_s: float = 600.0, poll_s: float = 0.5) -> None:
        """Wait until no job is queued or running (the queue has drained)."""
        deadline = time.monotonic() + timeout_s
        while True:
            counts = self.job_counts()
            if counts.get("queued", 0) == 0 and counts.get("running", 0) == 0:
                return
            if time.monotonic() > deadline:
                raise TimeoutError(f"queue not drained after {timeout_s} s: {counts}")
            time.sleep(poll_s)

    def job_counts(self) -> dict[str, int]:
        """Jobs by state (``GET /v1/jobs/counts``)."""
        return {str(k): int(v) for k, v in self.request("GET", "/v1/jobs/counts").json().items()}

    # -- the discovered world ------------------------------------------------------------------
    def get_frame_segments(self, frame_id: str) -> list[SegmentPublic]:
        page = self.request("GET", f"/v1/frames/{frame_id}/segments").json()
        return [SegmentPublic.model_validate(d) for d in page["data"]]

    def get_segment(self, segment_id: str) -> SegmentPublic:
        return self._get(f"/v1/segments/{segment_id}", SegmentPublic)

    def get_segment_crop(self, segment_id: str) -> bytes:
        return self.request("GET", f"/v1/segments/{segment_id}/crop.png").content

    def get_segment_points(self, segment_id: str) -> bytes:
        return self.request("GET", f"/v1/segments/{segment_id}/points.ply").content

    def list_instances(
        self, *, map_id: str | None = None, class_id: int | None = None
    ) -> list[InstancePublic]:
        return [
            InstancePublic.model_validate(d)
            for d in self._pages("/v1/instances", map_id=map_id, class_id=class_id, limit=500)
        ]

    def get_instance(self, instance_id: int) -> InstancePublic:
        return self._get(f"/v1/instances/{instance_id}", InstancePublic)

    def instance_last_seen(self, instance_id: int) -> LastSeen:
        return self._get(f"/v1/instances/{instance_id}/last-seen", LastSeen)

    def instance_history(
        self, instance_id: int, *, start: str | None = None, end: str | None = None
    ) -> list[Sighting]:
        return [
            Sighting.model_validate(d)
            for d in self._pages(
                f"/v1/instances/{instance_id}/history", limit=500, **{"from": start, "to": end}
            )
        ]

    def list_classes(self) -> list[ClassPublic]:
        return [ClassPublic.model_validate(d) for d in self._pages("/v1/classes", limit=500)]

    def get_class(self, class_id: int) -> ClassPublic:
        return self._get(f"/v1/classes/{class_id}", ClassPublic)

    def class_last_seen(self, class_id: int) -> LastSeen:
        return self._get(f"/v1/classes/{class_id}/last-seen", LastSeen)

    def class_history(
        self, class_id: int, *, start: str | None = None, end: str | None = None
    ) -> list[Sighting]:
        return [
            Sighting.model_validate(d)
            for d in self._pages(
                f"/v1/classes/{class_id}/history", limit=500, **{"from": start, "to": end}
            )
        ]

    def list_maps(self) -> list[MapPublic]:
        return [MapPublic.model_validate(d) for d in self._pages("/v1/maps")]

    def get_map(self, map_id: str) -> MapPublic:
        return self._get(f"/v1/maps/{map_id}", MapPublic)

    def put_map_settings(self, map_id: str, settings: MapSettings | dict[str, Any]) -> MapPublic:
        body = settings.model_dump() if isinstance(settings, MapSettings) else settings
        return MapPublic.model_validate(
            self.request("PUT", f"/v1/maps/{map_id}/settings", json=body).json()
        )

    def list_planes(self, map_id: str) -> list[PlanePublic]:
        return [PlanePublic.model_validate(d) for d in self._pages(f"/v1/maps/{map_id}/planes")]

    def put_region(
        self,
        map_id: str,
        name: str,
        polygon: list[list[float]],
        *,
        z_min: float | None = None,
        z_max: float | None = None,
    ) -> RegionPublic:
        body = {"polygon": polygon, "z_min": z_min, "z_max": z_max}
        path = f"/v1/maps/{map_id}/regions/{quote(name, safe='')}"  # names may hold ?, #, /
        return RegionPublic.model_validate(self.request("PUT", path, json=body).json())

    def list_regions(self, map_id: str) -> list[RegionPublic]:
        return [RegionPublic.model_validate(d) for d in self._pages(f"/v1/maps/{map_id}/regions")]

    def objects_at(
        self,
        map_id: str,
        *,
        at: str | None = None,
        bbox: tuple[float, float, float, float] | None = None,
    ) -> ObjectsAtPublic:
        params = {"at": at, "bbox": ",".join(map(str, bbox)) if bbox else None}
        return self._get(f"/v1/maps/{map_id}/objects", ObjectsAtPublic, **params)

    def changes(
        self, map_id: str, *, start: str, end: str | None = None, method: str = "fused"
    ) -> ChangesPublic:
        """Changes in [start, end) by ``method``: fused (default), graph or disappearance."""
        return self._get(
            f"/v1/maps/{map_id}/changes", ChangesPublic,
            **{"from": start, "to": end, "method": method},
        )  # fmt: skip

    def feature_events(
        self, map_id: str, *, start: str, end: str | None = None
    ) -> FeatureEventsPublic:
        """What the feature map saw go in [start, end), with the segments cut for it."""
        return self._get(
            f"/v1/maps/{map_id}/feature-events", FeatureEventsPublic, **{"from": start, "to": end}
        )

    # -- operations --------------------------------------------------------------------------
    def health(self) -> dict[str, Any]:
        return dict(self.request("GET", "/healthz").json())

    def ready(self) -> dict[str, Any]:
        """``/readyz`` answer; raises ApiError(503) while not ready."""
        return dict(self.request("GET", "/readyz").json())

    def wait_ready(self, *, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.ready()
                return
            except (httpx.TransportError, ApiError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def metrics(self) -> str:
        return self.request("GET", "/metrics").text

    def wait_for_job(
        self,
        job_id: str,
        *,
        timeout_s: float = 3600.0,
        poll_s: float = 0.5,
        on_progress: Any = None,
    ) -> JobPublic:
        """Poll one job until it is finished; ``on_progress(job)`` after every poll."""
        deadline = time.monotonic() + timeout_s
        while True:
            job = self.get_job(job_id)
            if on_progress is not None:
                on_progress(job)
            if job.state in FINISHED:
                return job
            if time.monotonic() > deadline:
                raise TimeoutError(f"job {job_id} unfinished after {timeout_s} s")
            time.sleep(poll_s)

    # -- batch reclustering ------------------------------------------------------------------
    def recluster(
        self,
        map_id: str,
        algorithm: str = "graph",
        params: dict[str, Any] | None = None,
        *,
        start: str | None = None,
        end: str | None = None,
        activate: bool = False,
    ) -> ClusteringAccepted:
        body: dict[str, Any] = {
            "algorithm": algorithm,
            "params": params or {},
            "activate": activate,
        }
        if start is not None:
            body["from"] = start
        if end is not None:
            body["to"] = end
        return ClusteringAccepted.model_validate(
            self.request("POST", f"/v1/maps/{map_id}/recluster", json=body).json()
        )

    def list_clusterings(self, map_id: str | None = None) -> list[ClusteringPublic]:
        return [
            ClusteringPublic.model_validate(d)
            for d in self._pages("/v1/clusterings", map_id=map_id, limit=500)
        ]

    def get_clustering(self, clustering_id: int) -> ClusteringPublic:
        return self._get(f"/v1/clusterings/{clustering_id}", ClusteringPublic)

    def activate_clustering(self, clustering_id: int) -> ClusteringAccepted:
        return ClusteringAccepted.model_validate(
            self.request("POST", f"/v1/clusterings/{clustering_id}/activate").json()
        )

    def post_labels(self, labels: list[dict[str, str]]) -> LabelsStored:
        """``labels``: ``{segment_id, object, class}`` each."""
        return LabelsStored.model_validate(
            self.request("POST", "/v1/labels", json={"labels": labels}).json()
        )

    def list_labels(self, map_id: str | None = None) -> list[LabelPublic]:
        return [
            LabelPublic.model_validate(d)
            for d in self._pages("/v1/labels", map_id=map_id, limit=500)
        ]

    def sweep(self, map_id: str, **request: Any) -> SweepAccepted:
        return SweepAccepted.model_validate(
            self.request("POST", f"/v1/maps/{map_id}/sweep", json=request).json()
        )

    def get_parameter_set(self, parameter_set_id: int) -> ParameterSetPublic:
        return self._get(f"/v1/parameter-sets/{parameter_set_id}", ParameterSetPublic)

    def activate_parameter_set(self, parameter_set_id: int) -> ClusteringAccepted:
        return ClusteringAccepted.model_validate(
            self.request("POST", f"/v1/parameter-sets/{parameter_set_id}/activate").json()
        )

    # -- schedules (admin) -------------------------------------------------------------------
    def create_schedule(self, **body: Any) -> SchedulePublic:
        return SchedulePublic.model_validate(
            self.request("POST", "/v1/schedules", json=body).json()
        )

    def list_schedules(self) -> list[SchedulePublic]:
        return [SchedulePublic.model_validate(d) for d in self._pages("/v1/schedules")]

    def update_schedule(self, schedule_id: int, **changes: Any) -> SchedulePublic:
        return SchedulePublic.model_validate(
            self.request("PATCH", f"/v1/schedules/{schedule_id}", json=changes).json()
        )

    def delete_schedule(self, schedule_id: int) -> None:
        self.request("DELETE", f"/v1/schedules/{schedule_id}")

    # -- admin -------------------------------------------------------------------------------
    def create_key(
        self, role: Role | str, *, name: str = "", robot_id: str | None = None
    ) -> ApiKeyCreated:
        body: dict[str, Any] = {"role": str(role), "name": name}
        if robot_id is not None:
            body["robot_id"] = robot_id
        return ApiKeyCreated.model_validate(
            self.request("POST", "/v1/admin/keys", json=body).json()
        )

    def list_keys(self) -> list[ApiKeyPublic]:
        return [ApiKeyPublic.model_validate(d) for d in self._pages("/v1/admin/keys")]

    def revoke_key(self, key_id: str) -> None:
        self.request("DELETE", f"/v1/admin/keys/{key_id}")


def _error(response: httpx.Response) -> ApiError:
    try:
        body = response.json()["error"]
        return ApiError(response.status_code, body["code"], body["message"], body.get("field"))
    except (ValueError, KeyError, TypeError):
        return ApiError(response.status_code, "http_error", response.text[:500])
