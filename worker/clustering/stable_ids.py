"""Stable ids for a new clustering: operators say "class 3", so a recluster must keep
calling the same group of segments 3 (DESIGN.md, Graph).

New clusters are matched to the current ids by maximum overlap, one to one (Hungarian
assignment, ``scipy.optimize.linear_sum_assignment``, solved per connected block of the
overlap graph so a large map is many small problems); ties go to the older (smaller) id.
Then the incremental graph's merge rule is applied: a new cluster that wholly contains an
older current id takes the oldest such id, as a union-find merge would. New clusters left
unmatched get fresh ids. A current id left without members (and without members outside
the reclustered segments) becomes an alias of the id of the cluster that took most of them.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from worker.graph import UnionFind

#: Entries kept per list of a stored diff (the counts are always complete).
DIFF_LIST_LIMIT = 200


@dataclass
class IdMapping:
    ids: dict[Hashable, int]  # new cluster label -> id
    aliases: dict[int, int]  # current id that lost its members -> the id that took them
    created: list[int] = field(default_factory=list)
    diff: dict[str, object] = field(default_factory=dict)

    def assign(self, labels: Sequence[Hashable]) -> list[int]:
        return [self.ids[label] for label in labels]


def _matches(
    counts: dict[tuple[Hashable, int], int], new_labels: list[Hashable], old_ids: list[int]
) -> dict[Hashable, int]:
    """Maximum-overlap one-to-one matching of one block; ties to the older id."""
    rows = {label: r for r, label in enumerate(new_labels)}
    old_sorted = sorted(old_ids)
    cols = {oid: c for c, oid in enumerate(old_sorted)}
    w = np.zeros((len(rows), len(cols)))
    for (label, oid), n in counts.items():
        w[rows[label], cols[oid]] = n
    # prefer older ids on ties; the bonuses of one assignment sum to < 1, so they never
    # outweigh a real difference in overlap
    eps = 0.5 / max(min(len(rows), len(cols)), 1)
    bonus = eps * (len(cols) - np.arange(len(cols))) / len(cols)
    r_idx, c_idx = linear_sum_assignment(w + bonus[None, :], maximize=True)
    return {new_labels[r]: old_sorted[c] for r, c in zip(r_idx, c_idx, strict=True) if w[r, c] > 0}


def stable_ids(
    labels: Sequence[Hashable],
    current: Sequence[int],
    *,
    new_id: Callable[[], int],
    still_used: set[int] | frozenset[int] = frozenset(),
) -> IdMapping:
    """Ids for the clusters ``labels[k]`` of segments whose current ids are ``current[k]``
    (0: none yet). ``still_used``: current ids that keep members outside these segments
    (other maps, outside the time window); they stay live even when no cluster takes them.
    """
    if len(labels) != len(current):
        raise ValueError("labels and current ids must have the same length")
    counts: Counter[tuple[Hashable, int]] = Counter()
    new_size: Counter[Hashable] = Counter(labels)
    old_size: Counter[int] = Counter()
    for label, oid in zip(labels, current, strict=True):
        if oid:
            counts[(label, int(oid))] += 1
            old_size[int(oid)] += 1

    # blocks of the overlap graph; nodes are ints (labels may be of mixed types)
    label_code = {label: k for k, label in enumerate(new_size)}
    old_code = {oid: len(label_code) + k for k, oid in enumerate(sorted(old_size))}
    blocks: UnionFind[int] = UnionFind(range(len(label_code) + len(old_code)))
    for label, oid in counts:
        blocks.union(label_code[label], old_code[oid])
    grouped: dict[int, list[tuple[Hashable, int]]] = defaultdict(list)
    for key in counts:
        grouped[blocks.find(label_code[key[0]])].append(key)

    ids: dict[Hashable, int] = {}
    for keys in grouped.values():
        block_counts = {k: counts[k] for k in keys}
        new_labels = list(dict.fromkeys(k[0] for k in keys))
        old_ids = sorted({k[1] for k in keys})
        ids.update(_matches(block_counts, new_labels, old_ids))

    # the merge rule: a cluster wholly containing an older current id takes the oldest one
    inside: dict[Hashable, list[int]] = defaultdict(list)
    for (label, oid), n in counts.items():
        if n == old_size[oid] and oid not in still_used:
            inside[label].append(oid)
    for label, olds in inside.items():
        oldest = min(olds)
        if label in ids and oldest < ids[label]:
            ids[label] = oldest
    # (a current id is used by one cluster at most: an id wholly inside a cluster has no
    # members elsewhere, so no other cluster was matched to it)

    created = []
    for label in dict.fromkeys(labels):
        if label not in ids:
            ids[label] = new_id()
            created.append(ids[label])

    live = set(ids.values())
    aliases: dict[int, int] = {}
    for oid in sorted(old_size):
        if oid in live or oid in still_used:
            continue
        takers = Counter({ids[label]: n for (label, o), n in counts.items() if o == oid})
        best = max(takers.items(), key=lambda kv: (kv[1], -kv[0]))[0]
        aliases[oid] = best

    return IdMapping(ids, aliases, created, _diff(counts, new_size, old_size, ids, created))


def _diff(
    counts: dict[tuple[Hashable, int], int],
    new_size: Counter[Hashable],
    old_size: Counter[int],
    ids: dict[Hashable, int],
    created: list[int],
) -> dict[str, object]:
    """What the new clustering does to the current ids: unchanged, changed (same id, other
    members), split (one current id's members in several new clusters), merged (one new
    cluster from several current ids), created, aliased."""
    to_new: dict[int, set[int]] = defaultdict(set)
    from_old: dict[int, set[int]] = defaultdict(set)
    for (label, oid), _ in counts.items():
        to_new[oid].add(ids[label])
        from_old[ids[label]].add(oid)
    sizes = {ids[label]: n for label, n in new_size.items()}
    unchanged = [
        i
        for i, olds in from_old.items()
        if olds == {i} and to_new[i] == {i} and sizes[i] == old_size[i]
    ]
    changed = [i for i in from_old if i in old_size and i not in set(unchanged)]
    split = {o: sorted(n) for o, n in to_new.items() if len(n) > 1}
    merged = {n: sorted(o) for n, o in from_old.items() if len(o) > 1}
    gone = sorted(o for o in old_size if o not in sizes)

    def cap(x: list[int] | dict[int, list[int]]) -> object:
        if isinstance(x, dict):
            return {str(k): v for k, v in list(sorted(x.items()))[:DIFF_LIST_LIMIT]}
        return sorted(x)[:DIFF_LIST_LIMIT]

    return {
        "counts": {
            "clusters": len(new_size),
            "current_ids": len(old_size),
            "unchanged": len(unchanged),
            "changed": len(changed),
            "split": len(split),
            "merged": len(merged),
            "created": len(created),
            "retired": len(gone),
        },
        "changed": cap(changed),
        "split": cap(split),
        "merged": cap(merged),
        "created": cap(created),
        "retired": cap(gone),
    }


def restore_ids(
    ids_of: Sequence[int],
    current: Sequence[int],
    *,
    still_used: set[int] | frozenset[int] = frozenset(),
) -> IdMapping:
    """Re-activation of a version whose labels are ids (a snapshot, or the ids a version
    had when it was last active): every segment gets its recorded id back, and a current
    id left without members becomes an alias of the recorded id that took most of them."""
    if len(ids_of) != len(current):
        raise ValueError("ids and current ids must have the same length")
    ids: dict[Hashable, int] = {int(i): int(i) for i in ids_of}
    counts: Counter[tuple[Hashable, int]] = Counter()
    new_size: Counter[Hashable] = Counter(int(i) for i in ids_of)
    old_size: Counter[int] = Counter()
    for label, oid in zip(ids_of, current, strict=True):
        if oid:
            counts[(int(label), int(oid))] += 1
            old_size[int(oid)] += 1
    aliases: dict[int, int] = {}
    for oid in sorted(old_size):
        if oid in ids or oid in still_used:
            continue
        takers = Counter({ids[label]: n for (label, o), n in counts.items() if o == oid})
        aliases[oid] = max(takers.items(), key=lambda kv: (kv[1], -kv[0]))[0]
    return IdMapping(ids, aliases, [], _diff(counts, new_size, old_size, ids, []))
