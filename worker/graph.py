"""Connected components of the segment graph (Mason 2014 Sec. VI): union-find where the
older (smaller) id survives a merge, so an operator's "class 3" keeps its meaning."""

from __future__ import annotations

from collections.abc import Hashable, Iterable
from typing import Generic, TypeVar

K = TypeVar("K", bound=Hashable)


class UnionFind(Generic[K]):
    """Disjoint sets with path compression; each set is named by its smallest member."""

    def __init__(self, items: Iterable[K] = ()) -> None:
        self._parent: dict[K, K] = {}
        for item in items:
            self.add(item)

    def add(self, item: K) -> None:
        self._parent.setdefault(item, item)

    def find(self, item: K) -> K:
        self.add(item)
        root = item
        while self._parent[root] != root:
            root = self._parent[root]
        while self._parent[item] != root:  # path compression
            self._parent[item], item = root, self._parent[item]
        return root

    def union(self, a: K, b: K) -> K:
        """Join the sets of a and b; the smaller root survives and is returned."""
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return ra
        keep, drop = (ra, rb) if ra < rb else (rb, ra)  # type: ignore[operator]
        self._parent[drop] = keep
        return keep

    def components(self) -> dict[K, list[K]]:
        out: dict[K, list[K]] = {}
        for item in self._parent:
            out.setdefault(self.find(item), []).append(item)
        return out


def survivor(ids: Iterable[int]) -> tuple[int, list[int]]:
    """For ids that must become one: (the oldest id, the ids that become its aliases)."""
    unique = sorted(set(ids))
    if not unique:
        raise ValueError("no ids to merge")
    return unique[0], unique[1:]
