"""Object partitioning by local convexity (LCCP: Stein, Schoeler, Papon, Woergoetter,
"Object partitioning using local convexity", CVPR 2014): over-segment a piece of surface
into small patches, classify each adjacency between patches as convex or concave from the
patches' centroids and normals (Sec. 3.1-3.2), and join patches across convex adjacencies
only (Sec. 3.3). Objects that touch meet at concave creases (a box on a box, a can against
a can); each object is mostly convex. Where two objects also meet flat (touching lids of one
height), a plane through their creases cuts that join (``planar_cuts``, after CPC:
Schoeler et al., CVPR 2015). Departures from the papers: ``split_concave``,
``planar_cuts``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from worker.geometry import dot3, finite3
from worker.planes import depth_sigma_m


@dataclass(frozen=True)
class Patches:
    """A partition of pixels of an organized cloud into small surface patches."""

    pixels: np.ndarray  # (N,) flat indices of the pixels partitioned (those with normals)
    label: np.ndarray  # (N,) patch of each of them, 0..P-1
    centroid: np.ndarray  # (P, 3)
    normal: np.ndarray  # (P, 3) unit, fitted to the patch's points
    normal_sigma: np.ndarray  # (P,) standard error of the normal's direction, radians
    size: np.ndarray  # (P,) pixels
    edges: np.ndarray  # (E, 2) adjacent patches (a < b)
    contact: np.ndarray  # (E,) 4-neighbour pixel pairs along each adjacency
    filled: np.ndarray  # (H * W,) patch of every pixel of the regions (nearest), -1 outside

    @property
    def count(self) -> int:
        return len(self.size)


def _neighbour_pairs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat index pairs of 4-neighbouring pixels that are both in ``mask``."""
    h, w = mask.shape
    flat = np.arange(h * w).reshape(h, w)
    right = mask[:, :-1] & mask[:, 1:]
    down = mask[:-1, :] & mask[1:, :]
    a = np.concatenate([flat[:, :-1][right], flat[:-1, :][down]])
    b = np.concatenate([flat[:, 1:][right], flat[1:, :][down]])
    return a, b


def _lattice_candidates(
    gv: np.ndarray, gu: np.ndarray, reg: np.ndarray, gh: int, gw: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One seed per (lattice cell, region) that has pixels; per pixel, the seeds of the
    3x3 cells around its own that belong to its region (-1 pads). Returns (first pixel of
    each seed, seed of each pixel, candidate seeds (N, 9 * depth))."""
    key = (gv * gw + gu) * (int(reg.max()) + 1) + reg
    _, seed_of, inverse = np.unique(key, return_index=True, return_inverse=True)
    cell_of_seed = gv[seed_of] * gw + gu[seed_of]
    order = np.argsort(cell_of_seed, kind="stable")
    counts = np.bincount(cell_of_seed, minlength=gh * gw)
    table = np.full((gh * gw, max(1, int(counts.max()))), -1, dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(counts)])
    table[cell_of_seed[order], np.arange(len(seed_of)) - start[cell_of_seed[order]]] = order
    cand = []
    for dv in (-1, 0, 1):
        for du in (-1, 0, 1):
            cv, cu = gv + dv, gu + du
            ok = (cv >= 0) & (cv < gh) & (cu >= 0) & (cu < gw)
            c = table[np.where(ok, cv * gw + cu, 0)]
            c[~ok] = -1
            cand.append(c)
    candidates = np.concatenate(cand, axis=1)
    candidates[reg[seed_of][np.maximum(candidates, 0)] != reg[:, None]] = -1
    return seed_of, inverse, candidates


def surface_patches(
    points: np.ndarray,
    normals: np.ndarray,
    region: np.ndarray,
    *,
    seed_px: int,
    seed_m: float,
    normal_weight: float = 1.0,
    iterations: int = 3,
) -> Patches:
    """Patches of the pixels of ``region`` (H, W int, -1 outside) that have a normal; a
    patch never spans two regions.

    Seeds lie on a lattice of ``seed_px`` pixels; each pixel joins the seed of the 3x3
    lattice cells around it that minimises the squared distance in space (in units of
    ``seed_m``) plus ``normal_weight`` (1 - cos) of the normals (VCCS, Papon et al. 2013,
    Sec. 3.2, without its colour term), and seeds move to their pixels' means for
    ``iterations`` rounds. A patch is then split into its 4-connected parts, and its normal
    is the plane fitted to its points. Two patches are adjacent where their pixels are
    4-neighbours, also through pixels without a normal (next to a depth jump, across a
    thin rim: each such pixel counts as its nearest patch's)."""
    if seed_px < 1 or seed_m <= 0:
        raise ValueError("seed_px and seed_m must be positive")
    full_h, full_w = region.shape
    rows_in, cols_in = np.nonzero(region >= 0)
    if not len(rows_in):
        raise ValueError("region is empty")
    # work in the box around the regions (the lattice stays aligned with the image's)
    r0 = int(rows_in.min()) // seed_px * seed_px
    c0 = int(cols_in.min()) // seed_px * seed_px
    r1, c1 = int(rows_in.max()) + 1, int(cols_in.max()) + 1
    region = region[r0:r1, c0:c1]
    h, w = region.shape
    reg_flat = region.reshape(-1)
    inside = np.flatnonzero(reg_flat >= 0)
    box_normals = normals[r0:r1, c0:c1].reshape(-1, 3)
    mask = np.zeros(h * w, dtype=bool)
    mask[inside[finite3(box_normals[inside])]] = True
    flat_idx = np.flatnonzero(mask)
    if not len(flat_idx):
        raise ValueError("region has no pixel with a normal")
    pts = points[r0:r1, c0:c1].reshape(-1, 3)[flat_idx].astype(np.float64)
    nrm = box_normals[flat_idx].astype(np.float64)
    reg = reg_flat[flat_idx]
    v, u = np.divmod(flat_idx, w)
    gh, gw = (h + seed_px - 1) // seed_px, (w + seed_px - 1) // seed_px
    seed_of, label, candidates = _lattice_candidates(v // seed_px, u // seed_px, reg, gh, gw)
    n_seeds = len(seed_of)
    # one feature a pixel: |f_p - f_c|^2 = |p - c|^2 / seed_m^2 + w (1 - n_p . n_c) for unit n
    weight = np.sqrt(normal_weight / 2.0)
    feature = np.hstack([pts / seed_m, nrm * weight]).astype(np.float32)
    centre = feature[seed_of].copy()
    invalid = candidates < 0
    safe = np.maximum(candidates, 0)
    rows = np.arange(len(safe))
    for _ in range(iterations):
        diff = feature[:, None, :] - centre[safe]
        dist = np.einsum("nkc,nkc->nk", diff, diff)
        dist[invalid] = np.inf
        label = safe[rows, np.argmin(dist, axis=1)]
        size = np.bincount(label, minlength=n_seeds).astype(np.float64)
        live = size > 0
        for k in range(6):
            sums = np.bincount(label, feature[:, k], n_seeds)[live]
            centre[live, k] = sums / size[live] if k < 3 else sums
        norm = np.linalg.norm(centre[live, 3:], axis=1, keepdims=True)
        centre[live, 3:] *= weight / np.maximum(norm, 1e-12)
    # split each patch into its 4-connected parts
    label_img = np.full(h * w, -1, dtype=np.int64)
    label_img[flat_idx] = label
    a, b = _neighbour_pairs(mask.reshape(h, w))
    same = label_img[a] == label_img[b]
    pos = np.full(h * w, -1, dtype=np.int64)
    pos[flat_idx] = np.arange(len(flat_idx))
    graph = coo_matrix(
        (np.ones(int(same.sum())), (pos[a[same]], pos[b[same]])),
        shape=(len(flat_idx), len(flat_idx)),
    )
    n_patches, part = connected_components(graph, directed=False)
    pixels = np.bincount(part, minlength=n_patches)
    per_axis = [np.bincount(part, pts[:, k], n_patches) for k in range(3)]
    centroid = np.column_stack(per_axis) / pixels[:, None]
    mean_normal = np.column_stack([np.bincount(part, nrm[:, k], n_patches) for k in range(3)])
    normal, sigma = _fitted_normals(pts, part, n_patches, centroid, mean_normal)
    # adjacency, with the pixels without a normal given to their nearest patch
    filled = np.full(h * w, -1, dtype=np.int64)
    filled[flat_idx] = part
    gap = (reg_flat >= 0) & ~mask
    if gap.any():
        _, (iv, iu) = distance_transform_edt(~mask.reshape(h, w), return_indices=True)
        nearest = (iv * w + iu).reshape(-1)
        take = gap & (reg_flat[nearest] == reg_flat)
        filled[take] = filled[nearest[take]]
    fa, fb = _neighbour_pairs((filled >= 0).reshape(h, w))
    across = filled[fa] != filled[fb]
    la, lb = filled[fa[across]], filled[fb[across]]
    pair, contact = np.unique(np.minimum(la, lb) * n_patches + np.maximum(la, lb),
                              return_counts=True)  # fmt: skip
    edges = np.column_stack(np.divmod(pair, n_patches))
    # back to the whole image's flat indices
    vv, uu = np.divmod(flat_idx, w)
    whole = (vv + r0) * full_w + (uu + c0)
    filled_whole = np.full(full_h * full_w, -1, dtype=np.int64)
    fv, fu = np.divmod(np.arange(h * w), w)
    filled_whole[(fv + r0) * full_w + (fu + c0)] = filled
    return Patches(whole, part, centroid, normal, sigma, pixels, edges, contact, filled_whole)


def _fitted_normals(
    pts: np.ndarray, part: np.ndarray, n: int, centroid: np.ndarray, mean_normal: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per patch, the normal of the plane fitted to its points (least eigenvector of the
    scatter), turned like the mean of its pixels' normals, and its standard error
    sqrt(lambda_min / (N lambda_mid)) in radians (the residual spread over the spread of
    the points across the plane); patches of fewer than 6 pixels keep the mean normal and
    an error of 30 degrees."""
    q = pts - centroid[part]
    cov = np.zeros((n, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.bincount(part, q[:, a] * q[:, b], n)
    size = np.bincount(part, minlength=n)
    eigval, eigvec = np.linalg.eigh(cov)
    normal = eigvec[:, :, 0]
    normal[dot3(normal, mean_normal) < 0] *= -1
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma = np.sqrt(np.maximum(eigval[:, 0], 0) / np.maximum(size * eigval[:, 1], 1e-12))
    small = size < 6
    mean = mean_normal / np.maximum(np.linalg.norm(mean_normal, axis=1, keepdims=True), 1e-12)
    normal[small] = mean[small]
    sigma[small | ~np.isfinite(sigma)] = np.radians(30.0)
    return normal, sigma


def convex_edges(
    patches: Patches,
    *,
    concavity_tolerance_deg: float = 10.0,
    noise_sigmas: float = 2.0,
    sanity: bool = True,
    smooth_share: float = 0.5,
) -> np.ndarray:
    """Which adjacencies join their patches (Stein et al. 2014, Sec. 3.1-3.2).

    With d = (x_i - x_j) / |x_i - x_j| and the normals n_i, n_j, a connection is convex
    when (n_i - n_j) . d > 0 (the surfaces bend away from each other). A concave one still
    joins when the angle beta between the normals is below ``concavity_tolerance_deg``
    (the paper's beta_thresh, 10 deg) plus ``noise_sigmas`` standard errors of the two
    normals, or when it continues a smooth bend: beyond both patches the surface bends
    the same way again by at least beta minus ``smooth_share`` of that tolerance on
    average (a bowl's or a mug's inside), which a crease between two objects does not.
    The sanity criterion (Sec. 3.2): where d runs nearly along the line the two patch
    planes meet in (s = n_i x n_j), the patches are a step, not a crease, so they do not
    join; d and s must be more than theta(beta) = 60 deg * sigmoid(0.25 (beta - 25 deg))
    apart."""
    i, j = patches.edges[:, 0], patches.edges[:, 1]
    ni, nj = patches.normal[i], patches.normal[j]
    d = patches.centroid[i] - patches.centroid[j]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    beta = np.degrees(np.arccos(np.clip(dot3(ni, nj), -1.0, 1.0)))
    convex = dot3(ni - nj, d) > 0
    noise = np.degrees(np.hypot(patches.normal_sigma[i], patches.normal_sigma[j]))
    tolerance = concavity_tolerance_deg + noise_sigmas * noise
    ok = convex | (beta < tolerance)
    ok |= _continues_bend(patches, beta, convex, tolerance, smooth_share)
    if sanity:
        s = np.cross(ni, nj)
        s_norm = np.linalg.norm(s, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cos_theta = np.nan_to_num(np.abs(dot3(s, d)) / s_norm, nan=0.0)
        theta = np.degrees(np.arccos(np.clip(cos_theta, 0.0, 1.0)))
        theta_min = 60.0 / (1.0 + np.exp(-0.25 * (beta - 25.0)))
        ok &= ~((theta < theta_min) & (s_norm > 1e-6))
    return ok


def _continues_bend(
    patches: Patches,
    beta: np.ndarray,
    convex: np.ndarray,
    tolerance: np.ndarray,
    share: float,
) -> np.ndarray:
    """Concave adjacencies (i, j) beyond tolerance where the largest concave bend from j
    onwards (to a neighbour farther along i -> j) and from i backwards average at least
    beta - ``share`` * tolerance."""
    e = patches.edges
    out = np.zeros(len(e), dtype=bool)
    todo = np.flatnonzero(~convex & (beta >= tolerance))
    if not len(todo):
        return out
    neighbours: list[list[tuple[int, int]]] = [[] for _ in range(patches.count)]
    for k, (a, b) in enumerate(e):
        neighbours[a].append((int(b), k))
        neighbours[b].append((int(a), k))
    c = patches.centroid
    for k in todo.tolist():
        i, j = int(e[k, 0]), int(e[k, 1])
        bends = []
        for near, far in ((j, i), (i, j)):
            ahead = c[near] - c[far]
            bend = 0.0
            for m, km in neighbours[near]:
                if m != far and not convex[km] and float(np.dot(c[m] - c[near], ahead)) > 0:
                    bend = max(bend, float(beta[km]))
            bends.append(bend)
        out[k] = beta[k] - 0.5 * (bends[0] + bends[1]) <= share * tolerance[k]
    return out


def planar_cuts(
    patches: Patches,
    join: np.ndarray,
    *,
    tolerance_m: float,
    reach_m: float,
    min_score: float = 2.0 / 3.0,
    max_cuts: int = 8,
    min_part_pixels: int = 0,
) -> np.ndarray:
    """``join`` with the joins a plane through a component's creases cuts removed
    (Constrained Planar Cuts: Schoeler, Papon, Woergoetter, CVPR 2015, Sec. 3).

    LCCP joins two objects through any one convex or flat adjacency, so three cans in a
    row whose lids touch are one component although the walls between them meet in
    concave creases all the way down. CPC cuts such a component with a plane through its
    creases: the creases inside a component (concave adjacencies its other joins go
    around) vote for planes, each weighted by its concavity angle times the alignment of
    the adjacency's direction with the plane's normal (their directional weighting, Sec.
    3.2); the best plane cuts every adjacency that straddles it within ``reach_m`` of its
    creases (their locally constrained cut, Sec. 3.3), if creases are at least
    ``min_score`` of that cut's boundary pixels (the rest are the joins it removes: two
    convex objects touch in creases and meet flat only where they are tangent) and the
    cut separates the component into at least two parts of ``min_part_pixels`` (a sliver
    cut off would join a neighbour again in ``convex_groups``). At most ``max_cuts``
    planes are tried, best first.

    Departures (measured in docs/benchmarks.md, nineteenth stop): the planes are grown
    from each crease in turn (``_crease_plane``) instead of from random triples, because
    the creases between two cylinders lie along one line, which a triple of points does
    not orient; a cut is accepted by our own score, the creases' share of its boundary,
    2/3 chosen on the labelled real scenes (at 1/2 both sets lost precision)."""
    e = patches.edges
    if not len(e):
        return join
    join = join.copy()
    c = patches.centroid
    mid = 0.5 * (c[e[:, 0]] + c[e[:, 1]])
    d = c[e[:, 1]] - c[e[:, 0]]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    ni, nj = patches.normal[e[:, 0]], patches.normal[e[:, 1]]
    beta = np.degrees(np.arccos(np.clip(dot3(ni, nj), -1.0, 1.0)))
    crease = ~join & (dot3(ni - nj, -d) <= 0)  # concave, not a step the sanity test cut
    weight = patches.contact.astype(float)
    n = patches.count
    for _ in range(max_cuts):
        graph = coo_matrix((np.ones(int(join.sum())), (e[join, 0], e[join, 1])), shape=(n, n))
        count, group = connected_components(graph, directed=False)
        ga = group[e[:, 0]]
        inside = ga == group[e[:, 1]]
        voters = np.flatnonzero(crease & inside)
        best: tuple[float, np.ndarray, np.ndarray] | None = None
        for k in voters.tolist():
            normal, centre, score = _crease_plane(k, voters[ga[voters] == ga[k]], mid, d,
                                                  beta, tolerance_m)  # fmt: skip
            if best is None or score > best[0]:
                best = (score, normal, centre)
        if best is None:
            break
        _, normal, centre = best
        side = dot3(c - centre, np.broadcast_to(normal, c.shape)) > 0
        straddle = inside & (side[e[:, 0]] != side[e[:, 1]])
        near = np.abs(dot3(mid - centre, np.broadcast_to(normal, mid.shape))) <= tolerance_m
        on_plane = np.flatnonzero(crease & straddle & near)
        cut = np.zeros(len(e), dtype=bool)
        if len(on_plane):
            gap = np.linalg.norm(mid[:, None, :] - mid[None, on_plane, :], axis=2).min(axis=1)
            cut = straddle & (gap <= reach_m)
        creased = float(weight[cut & crease].sum())
        total = creased + float(weight[cut & join].sum())
        crease[on_plane] = False  # a plane is tried once
        if not total or creased < min_score * total:
            continue
        trial = join & ~cut
        graph = coo_matrix((np.ones(int(trial.sum())), (e[trial, 0], e[trial, 1])), shape=(n, n))
        parts, part = connected_components(graph, directed=False)
        split = np.unique(part[np.isin(group, group[e[cut, 0]])])
        large = np.bincount(part, patches.size)[split] >= min_part_pixels
        if parts > count and int(large.sum()) >= 2:
            join = trial
            crease[cut] = False
    return join


def _crease_plane(
    seed: int,
    voters: np.ndarray,
    mid: np.ndarray,
    d: np.ndarray,
    beta: np.ndarray,
    tolerance_m: float,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The plane through crease ``seed`` with its direction as the normal, refined three
    times over the creases of ``voters`` within ``tolerance_m`` of it that cross it
    (|n . d| > 0.5), weighted by beta |n . d|: centre their mean midpoint; normal their
    mean direction, less its part along a line the midpoints spread along (a groove), or
    the normal of the plane they spread in (a crease around a box on a box). Returns
    (normal, centre, score: the summed weight)."""
    normal, centre = d[seed].copy(), mid[seed].copy()
    score = 0.0
    for _ in range(3):
        align = d[voters] @ normal
        near = np.abs((mid[voters] - centre) @ normal) <= tolerance_m
        use = near & (np.abs(align) > 0.5)
        if not use.any():
            break
        w = beta[voters][use] * np.abs(align[use])
        score = float(w.sum())
        turned = d[voters][use] * np.sign(align[use])[:, None]
        mean = (w[:, None] * turned).sum(axis=0)
        centre = (w[:, None] * mid[voters][use]).sum(axis=0) / w.sum()
        # the plane holds the creases: across the directions they spread in
        q = mid[voters][use] - centre
        spread, axes = np.linalg.eigh((w[:, None] * q).T @ q / w.sum())
        along = axes[:, spread > (0.5 * tolerance_m) ** 2]
        if along.shape[1] >= 2:
            mean = axes[:, 0] * np.sign(float(axes[:, 0] @ mean) or 1.0)
        elif along.shape[1] == 1:
            mean = mean - float(mean @ along[:, 0]) * along[:, 0]
        normal = mean / max(float(np.linalg.norm(mean)), 1e-12)
    return normal, centre, score


def convex_groups(patches: Patches, join: np.ndarray, *, min_size: int = 0) -> np.ndarray:
    """Group of each patch: the components of the graph of the ``join`` adjacencies
    (Sec. 3.3); then, as LCCP merges small segments, each group smaller than ``min_size``
    pixels joins the adjacent group it shares the longest boundary with, rounds at a time,
    a small group only into one larger by (size, id), so no two wait on each other."""
    n = patches.count
    e = patches.edges[join]
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, group = connected_components(graph, directed=False)
    if min_size <= 0 or not len(patches.edges):
        return group
    while True:
        count = int(group.max()) + 1
        size = np.bincount(group, patches.size, minlength=count)
        ga, gb = group[patches.edges[:, 0]], group[patches.edges[:, 1]]
        small = size < min_size
        pick = (ga != gb) & (small[ga] | small[gb])
        if not pick.any():
            return group
        # each small side of an adjacency looks at the other side
        src = np.concatenate([ga[pick], gb[pick]])
        dst = np.concatenate([gb[pick], ga[pick]])
        w = np.concatenate([patches.contact[pick], patches.contact[pick]]).astype(float)
        keep = small[src]
        src, dst, w = src[keep], dst[keep], w[keep]
        pair, inverse = np.unique(src * count + dst, return_inverse=True)
        total = np.bincount(inverse, w)
        s_of, d_of = np.divmod(pair, count)
        # the longest boundary, then the larger neighbour, then the lower id
        order = np.lexsort((d_of, -size[d_of], -total, s_of))
        first = np.r_[True, s_of[order][1:] != s_of[order][:-1]]
        best_s, best_d = s_of[order][first], d_of[order][first]
        target = np.arange(count)
        up = (~small[best_d]) | (size[best_d] > size[best_s]) | (
            (size[best_d] == size[best_s]) & (best_d > best_s)
        )
        target[best_s[up]] = best_d[up]
        if (target == np.arange(count)).all():
            return group
        while True:
            nxt = target[target]
            if (nxt == target).all():
                break
            target = nxt
        _, group = np.unique(target[group], return_inverse=True)


def patch_size_m(
    depth_m: float, fx: float, *, min_m: float = 0.02, max_normal_error_deg: float = 5.0
) -> float:
    """Side of a surface patch whose fitted normal is good to ``max_normal_error_deg`` at
    this range: a plane fitted to N = (L / p)^2 points of noise sigma across a side L has a
    normal error of about sigma sqrt(12) / (L sqrt(N)) = sigma sqrt(12) p / L^2, p the
    footprint of a pixel, so L = sqrt(sqrt(12) sigma p / error); at least ``min_m`` (2 cm
    at 1 m, 4.3 cm at 2 m, 8 cm at 3 m with a Kinect's noise)."""
    sigma = float(depth_sigma_m(np.array([depth_m]))[0])
    error = np.radians(max_normal_error_deg)
    return max(min_m, float(np.sqrt(np.sqrt(12.0) * sigma * (depth_m / fx) / error)))


def split_concave(
    pieces: list[np.ndarray],
    points: np.ndarray,
    normals: np.ndarray,
    depth_m: np.ndarray,
    fx: float,
    *,
    min_patch_m: float = 0.02,
    max_normal_error_deg: float = 5.0,
    concavity_tolerance_deg: float = 10.0,
    noise_sigmas: float = 2.0,
    min_part_pixels: int = 0,
    min_patches_across: int = 5,
) -> list[np.ndarray]:
    """Cut connected pieces of an organized cloud (flat pixel indices) at concave creases.

    Parameters
    ----------
    pieces : flat pixel indices of each connected piece
    points, normals : (H, W, 3) map-frame points and unit normals (NaN where unknown)
    depth_m : (H, W) camera depth, for each piece's patch size (``patch_size_m``)
    fx : focal length in pixels of these images
    min_part_pixels : parts smaller than this join a neighbour (``convex_groups``)
    min_patches_across : pieces narrower or shorter in the image than this many patches
        are kept whole (two patches each side of the one a crease crosses)

    Departures from the paper (measured in docs/benchmarks.md):
    - patches are made on the image grid of the organized cloud, by k-means in position and
      normal from seeds on a lattice (the idea of VCCS, Papon et al., CVPR 2013), and their
      size follows the sensor's noise at the range (``patch_size_m``) instead of one size;
    - the concavity tolerance grows with the uncertainty of the two patches' normals, and a
      concave adjacency that continues a smooth bend on both sides (a bowl's inside) is not a
      crease (``convex_edges``);
    - the extended convexity criterion (Sec. 3.1) is left out: on the labelled mOSD scenes it
      cut 27% of the adjacencies inside objects against 17% without it;
    - a piece narrower than ``min_patches_across`` patches is not cut: a crease is measured
      by two patches on either side of the one it crosses."""
    h, w, _ = points.shape
    depth = depth_m.reshape(-1)
    batches: dict[int, tuple[float, list[int]]] = {}
    out: list[np.ndarray] = []
    for k, p in enumerate(pieces):
        d = float(np.median(depth[p]))  # candidates all have depth
        size_m = patch_size_m(d, fx, min_m=min_patch_m, max_normal_error_deg=max_normal_error_deg)
        seed_px = max(2, int(round(size_m * fx / d)))
        v, u = np.divmod(p, w)
        span = min(int(v.max() - v.min()), int(u.max() - u.min())) + 1
        if span < min_patches_across * seed_px:
            out.append(p)
            continue
        batches.setdefault(seed_px, (size_m, []))[1].append(k)
    for seed_px, (size_m, ks) in sorted(batches.items()):
        out += _split_batch([pieces[k] for k in ks], points, normals, seed_px=seed_px,
                            seed_m=size_m, concavity_tolerance_deg=concavity_tolerance_deg,
                            noise_sigmas=noise_sigmas, min_part_pixels=min_part_pixels)  # fmt: skip
    return out


def _split_batch(
    pieces: list[np.ndarray],
    points: np.ndarray,
    normals: np.ndarray,
    *,
    seed_px: int,
    seed_m: float,
    concavity_tolerance_deg: float,
    noise_sigmas: float,
    min_part_pixels: int,
) -> list[np.ndarray]:
    """``split_concave`` for pieces that share one patch size."""
    h, w, _ = points.shape
    region = np.full(h * w, -1, dtype=np.int64)
    for k, p in enumerate(pieces):
        region[p] = k
    if not np.isfinite(normals.reshape(-1, 3)[region >= 0]).all(axis=1).any():
        return pieces
    patches = surface_patches(points, normals, region.reshape(h, w), seed_px=seed_px,
                              seed_m=seed_m)  # fmt: skip
    join = convex_edges(patches, concavity_tolerance_deg=concavity_tolerance_deg,
                        noise_sigmas=noise_sigmas)  # fmt: skip
    join = planar_cuts(patches, join, tolerance_m=seed_m, reach_m=2.0 * seed_m,
                       min_part_pixels=min_part_pixels)  # fmt: skip
    group = convex_groups(patches, join, min_size=min_part_pixels)
    of_pixel = np.where(patches.filled >= 0, group[np.maximum(patches.filled, 0)], -1)
    out = []
    for p in pieces:
        g = of_pixel[p]
        labels = np.unique(g[g >= 0])
        if len(labels) <= 1:
            out.append(p)
            continue
        g = np.where(g >= 0, g, labels[np.argmax(np.bincount(g[g >= 0])[labels])])
        out += [np.sort(p[g == label]) for label in labels]
    return out
