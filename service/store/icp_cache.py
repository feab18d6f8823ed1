"""ICP results per frame pair and parameter hash (Mason 2014 Sec. IV: "the results are
cached in the database"), so a pair is registered once, ever, whichever way it is asked."""

from __future__ import annotations

from typing import Any

from pymongo.database import Database

from models.association import IcpAlignmentDoc
from models.clock import ts, utcnow
from service.store.util import Write, apply_all, find_ids


def cache_key(frame_a: str, frame_b: str, params_key: str) -> str:
    """Key of the unordered pair {a, b} under one set of ICP parameters."""
    first, second = sorted((frame_a, frame_b))
    return f"{first}|{second}|{params_key}"


def entry(
    source: str,
    target: str,
    params_key: str,
    *,
    transform: list[float],
    fitness: float,
    rmse: float,
    accepted: bool,
    seconds: float,
) -> dict[str, Any]:
    """The cached document of the alignment of ``source`` onto ``target`` (without _id)."""
    return {
        "source": source,
        "target": target,
        "params": params_key,
        "transform": transform,
        "fitness": fitness,
        "rmse": rmse,
        "accepted": 1 if accepted else 0,
        "seconds": seconds,
        "computed_at": ts(utcnow()),
    }


class IcpCacheRepository:
    def __init__(self, db: Database[dict[str, Any]]) -> None:
        self._col = db["icp_cache"]

    def get(self, frame_a: str, frame_b: str, params_key: str) -> IcpAlignmentDoc | None:
        """The cached alignment of the pair, whichever way it was computed; the caller
        inverts it when it asked for the other direction."""
        doc = self._col.find_one({"_id": cache_key(frame_a, frame_b, params_key)})
        return IcpAlignmentDoc.from_mongo(doc) if doc else None

    def get_many(
        self, frame: str, others: list[str], params_key: str
    ) -> dict[str, IcpAlignmentDoc]:
        """``get`` for the pairs (frame, other) of several others in one query, by other."""
        pairs = self.get_pairs([(frame, o) for o in others], params_key)
        return {other: doc for (_, other), doc in pairs.items()}

    def get_pairs(
        self, pairs: list[tuple[str, str]], params_key: str
    ) -> dict[tuple[str, str], IcpAlignmentDoc]:
        """``get`` for many pairs in one query, by the pair as asked."""
        keys = {cache_key(a, b, params_key): (a, b) for a, b in pairs}
        if not keys:
            return {}
        found = find_ids(self._col, list(keys))
        return {keys[d["_id"]]: IcpAlignmentDoc.from_mongo(d) for d in found}

    def put_many(self, entries: list[dict[str, Any]]) -> None:
        """Store alignments made by ``entry`` in one write (first writer wins)."""
        apply_all(
            self._col,
            [
                Write(
                    {"_id": cache_key(e["source"], e["target"], e["params"])},
                    {"$setOnInsert": e},
                    upsert=True,
                )
                for e in entries
            ],
        )

    def count(self) -> int:
        return self._col.count_documents({})
