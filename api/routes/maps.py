"""``/v1/maps``: maps, their settings, planes, named regions, objects at a time, changes."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Path, Query

from api.deps import Admin, Operator, StoreDep, WorldDep
from api.routes.objects_common import ToQuery, parse_time
from models.clock import ts
from models.common import ID_PATTERN, NAME_PATTERN, ErrorResponse, Page
from models.world import (
    ChangesPublic,
    FeatureEventsPublic,
    MapPublic,
    MapSettings,
    ObjectsAtPublic,
    PlanePublic,
    RegionIn,
    RegionPublic,
)
from service.errors import NotFound, ValidationFailed

router = APIRouter(prefix="/v1/maps", tags=["maps"])
_ERRORS: dict[int | str, dict[str, Any]] = {
    s: {"model": ErrorResponse} for s in (401, 403, 404, 422)
}
MapPath = Annotated[str, Path(pattern=ID_PATTERN, max_length=128)]
NamePath = Annotated[str, Path(pattern=NAME_PATTERN, max_length=128)]


def _map(store: StoreDep, map_id: str) -> MapPublic:
    found = store.maps.get(map_id)
    if found is None:
        raise NotFound(f"map {map_id!r} not found", field="map_id")
    return found


def _with_stamps(store: StoreDep, found: MapPublic) -> MapPublic:
    ends = store.frames.stamp_range(found.map_id)
    if ends is None:
        return found
    return found.model_copy(update={"first_stamp": ends[0], "last_stamp": ends[1]})


@router.get("", response_model=Page[MapPublic])
def list_maps(store: StoreDep, _: Operator) -> Page[MapPublic]:
    found = [m for m in (store.maps.get(i) for i in store.maps.ids()) if m is not None]
    maps = [_with_stamps(store, m) for m in found]
    return Page[MapPublic](data=maps, count=len(maps))


@router.get("/{map_id}", response_model=MapPublic, responses=_ERRORS)
def get_map(map_id: MapPath, store: StoreDep, _: Operator) -> MapPublic:
    """A map's settings and the stamps of its first and last frame."""
    return _with_stamps(store, _map(store, map_id))


@router.put("/{map_id}/settings", response_model=MapPublic, responses=_ERRORS)
def put_settings(map_id: MapPath, body: MapSettings, store: StoreDep, _: Admin) -> MapPublic:
    """Pipeline parameters of a map (floor height, class thresholds H, V, F); frames
    processed from now on use them (a recluster applies them to the past)."""
    store.maps.put_settings(map_id, body)
    return _map(store, map_id)


@router.get("/{map_id}/planes", response_model=Page[PlanePublic], responses=_ERRORS)
def list_planes(map_id: MapPath, store: StoreDep, _: Operator) -> Page[PlanePublic]:
    """The global supporting-plane state (Mason 2014 Sec. V)."""
    _map(store, map_id)
    planes = store.planes.public(map_id)
    return Page[PlanePublic](data=planes, count=len(planes))


@router.get("/{map_id}/regions", response_model=Page[RegionPublic], responses=_ERRORS)
def list_regions(map_id: MapPath, store: StoreDep, _: Operator) -> Page[RegionPublic]:
    regions = store.maps.regions(map_id)
    return Page[RegionPublic](data=regions, count=len(regions))


@router.put("/{map_id}/regions/{name:path}", response_model=RegionPublic, responses=_ERRORS)
def put_region(
    map_id: MapPath, name: NamePath, body: RegionIn, store: StoreDep, _: Operator
) -> RegionPublic:
    """Name a polygon of the map (e.g. "kitchen-table"); answers name the region a sighting
    is in."""
    return store.maps.put_region(map_id, name, body)


@router.delete("/{map_id}/regions/{name:path}", status_code=204, responses=_ERRORS)
def delete_region(map_id: MapPath, name: NamePath, store: StoreDep, _: Operator) -> None:
    if not store.maps.delete_region(map_id, name):
        raise NotFound(f"region {name!r} not found in map {map_id!r}", field="name")


_NUMBER = r"-?[0-9]{1,6}(\.[0-9]{1,6})?"
#: four decimal numbers in metres (the schema's pattern; the minimum may not exceed the
#: maximum, which only the route can check)
BBOX_PATTERN = rf"^{_NUMBER}(,{_NUMBER}){{3}}$"


def _bbox(value: str | None) -> tuple[float, float, float, float] | None:
    if value is None:
        return None
    try:
        x0, y0, x1, y1 = (float(v) for v in value.split(","))
    except ValueError as exc:
        raise ValidationFailed("bbox is min_x,min_y,max_x,max_y in metres", field="bbox") from exc
    if x0 > x1 or y0 > y1:
        raise ValidationFailed("bbox minimum exceeds maximum", field="bbox")
    return x0, y0, x1, y1


@router.get("/{map_id}/objects", response_model=ObjectsAtPublic, responses=_ERRORS)
def objects_at(
    map_id: MapPath,
    world: WorldDep,
    store: StoreDep,
    _: Operator,
    at: Annotated[str | None, Query(description="RFC 3339 or epoch seconds; default now")] = None,
    bbox: Annotated[
        str | None, Query(pattern=BBOX_PATTERN, description="min_x,min_y,max_x,max_y in metres")
    ] = None,
) -> ObjectsAtPublic:
    """Which instances were where at time ``at``, by their last sighting before it."""
    _map(store, map_id)
    when = parse_time(at, "at") or datetime.now(UTC)
    found = world.objects_at(map_id, when, _bbox(bbox))
    return ObjectsAtPublic(map_id=map_id, at=when, data=found, count=len(found))


FromRequired = Annotated[
    str, Query(alias="from", min_length=1, description="RFC 3339 or epoch seconds")
]


def _window(from_: str, to: str | None) -> tuple[datetime, datetime]:
    """``[from, to)`` of a query; ``to`` defaults to now and may not be before ``from``."""
    start = parse_time(from_, "from")
    assert start is not None  # required, and not empty, by the schema
    end = parse_time(to, "to") or datetime.now(UTC)
    if end < start:
        raise ValidationFailed("to is before from", field="to")
    return start, end


@router.get("/{map_id}/changes", response_model=ChangesPublic, responses=_ERRORS)
def changes(
    map_id: MapPath,
    world: WorldDep,
    store: StoreDep,
    _: Operator,
    from_: FromRequired,
    to: ToQuery = None,
    method: Annotated[
        Literal["fused", "graph", "disappearance"],
        Query(description="graph, disappearance (the feature map's events) or both fused"),
    ] = "fused",
) -> ChangesPublic:
    """Changes in ``[from, to)``, each with the method that found it.

    ``graph``: instances that appeared, disappeared or moved in ``[from, to)`` (a frame
    stamped at ``from`` is in the window, one at ``to`` is not). An instance disappeared
    when a frame in the window saw its place empty (the depth there lies beyond the object)
    and none had before the window; it appeared when first seen in the window (or seen in it
    again after no sighting in as long a time before it: an object brought back to its old
    place) at a place a frame had seen empty before it, with the depth beyond it all around
    (within 2 cells of 16 px: allowing for the localization error). Each check looks back as
    long a time before ``from`` as the window lasts. A disappeared instance and a newly seen
    one of its class (or of a class whose views looked alike to it by colour and dimensions)
    are one move, the nearest pairs first, at any distance; an instance of one segment is no
    appearance on its own. ``disappearance``: what the feature map saw go (features that
    should have been seen and were not, their place seen through; Mason 2012) or come (seen
    now where frames had seen the place empty), a disappearance and an appearance of one
    class paired into a move. ``fused`` (the default): the graph's changes, each
    ``confirmed`` where an event agrees."""
    _map(store, map_id)
    start, end = _window(from_, to)
    found = world.changes(map_id, start, end, method)
    return ChangesPublic(map_id=map_id, **{"from": start}, to=end, data=found, count=len(found))


@router.get("/{map_id}/feature-events", response_model=FeatureEventsPublic, responses=_ERRORS)
def feature_events(
    map_id: MapPath,
    store: StoreDep,
    _: Operator,
    from_: FromRequired,
    to: ToQuery = None,
) -> FeatureEventsPublic:
    """What the feature map saw go or come in ``[from, to)`` (by the time it was noticed),
    with the segments the backtracking segmenter cut for it (Mason 2012 Sec. V-VI)."""
    _map(store, map_id)
    start, end = _window(from_, to)
    found = store.feature_events.between(map_id, ts(start), ts(end))
    data = [e.to_public() for e in found]
    return FeatureEventsPublic(map_id=map_id, data=data, count=len(data))
