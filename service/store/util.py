"""Small helpers shared by repositories: documents ready for storage (times as float
seconds, ``models.clock``), reads and writes of many documents at once."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import datetime
from enum import Enum
from typing import Any, NamedTuple

from pymongo import UpdateOne
from pymongo.collection import Collection

from models.clock import ts


def encode(value: Any) -> Any:
    """A document ready for storage: datetimes -> float seconds, enums -> values, tuples ->
    lists, recursively."""
    if isinstance(value, datetime):
        return ts(value)
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, dict):
        return {k: encode(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [encode(v) for v in value]
    return value


def find_ids(
    col: Collection[dict[str, Any]], ids: list[Any], projection: Any = None
) -> list[dict[str, Any]]:
    """The documents with these ids, in one reply: a cursor's first batch holds 101 by
    default and a getMore brings the rest, one more round trip for larger reads."""
    if not ids:
        return []
    return list(col.find({"_id": {"$in": ids}}, projection, batch_size=len(ids)))


def update_matching(col: Any, field: str, values: list[Any], update: dict[str, Any]) -> list[Any]:
    """``update_many`` on documents whose ``field`` equals one of ``values``, via their ids;
    returns those ids.

    nx-27017 0.8.1 answers a ``find`` on an indexed field from the index but scans the whole
    collection for an ``update_many`` with the same filter (~85 ms at 20,000 documents,
    measured); an update by ``_id`` uses the id index. So look the ids up first, then update
    by ids. Callers hold the map lock, so nothing joins the set between the two steps."""
    ids = [d["_id"] for v in values for d in col.find({field: v}, {"_id": 1})]
    if ids:
        col.update_many({"_id": {"$in": ids}}, update)
    return ids


class Write(NamedTuple):
    """One update by filter, made now (``apply``) or later in a bulk (``apply_all``)."""

    filter: dict[str, Any]
    update: dict[str, Any]
    upsert: bool = False

    def apply(self, col: Collection[dict[str, Any]]) -> None:
        col.update_one(self.filter, self.update, upsert=self.upsert)


def apply_all(col: Collection[dict[str, Any]], writes: list[Write]) -> None:
    """The writes in order, in one command (one alone as a plain update: mongomock's
    bulk_write does not take pymongo's UpdateOne)."""
    if len(writes) == 1:
        writes[0].apply(col)
    elif writes:
        col.bulk_write([UpdateOne(w.filter, w.update, upsert=w.upsert) for w in writes])


def newest_first(
    col: Collection[dict[str, Any]],
    query: dict[str, Any],
    fields: Any,
    *,
    upper: float,
    lower: float | None = None,
    page: int = 256,
) -> Iterator[list[dict[str, Any]]]:
    """The documents of ``query`` with ``lower <= stamp <= upper``, newest first, in pages
    of at most ``page``, each document once, read only as far as the caller iterates.

    Each page is a query with a limit, by the stamp index: nx-27017 0.8.1 sorts a whole
    unlimited result before answering (3.5-14 s at 100,000 segments). A stamp shared across
    a page's end is read again and its documents skipped; a page all of one stamp is
    followed by the rest of that stamp at once."""
    strict, seen = False, set[Any]()
    while True:
        window: dict[str, float] = {("$lt" if strict else "$lte"): upper}
        if lower is not None:
            window["$gte"] = lower
        docs = list(col.find({**query, "stamp": window}, fields).sort("stamp", -1).limit(page))
        fresh = [d for d in docs if d["_id"] not in seen]
        if fresh:
            yield fresh
        if len(docs) < page:
            return
        low = min(float(d["stamp"]) for d in docs)
        if low == upper:  # a whole page at one stamp: the rest of that stamp, then below it
            known = seen | {d["_id"] for d in docs}
            rest = [d for d in col.find({**query, "stamp": upper}, fields)
                    if d["_id"] not in known]  # fmt: skip
            if rest:
                yield rest
            strict, seen = True, set()
        else:
            upper, strict = low, False
            seen = {d["_id"] for d in docs if float(d["stamp"]) == low}
