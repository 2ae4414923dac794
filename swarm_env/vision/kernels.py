"""numba kernels of the feature extractor: skeletonisation and the skeleton's longest path.

Pure functions over arrays; coordinates are (row, col) pixel indices.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def neighbour_offsets():
    """(row, col) offsets of the 8-neighbourhood in Zhang-Suen order P2..P9: north, clockwise.

    Returns two (8,) int64 arrays.
    """
    return (np.array([-1, -1, 0, 1, 1, 1, 0, -1], dtype=np.int64),
            np.array([0, 1, 1, 1, 0, -1, -1, -1], dtype=np.int64))


@njit(cache=True)
def foreground_pixels(img):
    """(row, col) of every nonzero pixel of a 2D array, in row-major order: two (n,) int64."""
    h, w = img.shape
    n = 0
    for r in range(h):
        for c in range(w):
            if img[r, c]:
                n += 1
    rows = np.empty(n, np.int64)
    cols = np.empty(n, np.int64)
    k = 0
    for r in range(h):
        for c in range(w):
            if img[r, c]:
                rows[k] = r
                cols[k] = c
                k += 1
    return rows, cols


@njit(cache=True)
def thinning_table():
    """Zhang-Suen's deletion test for every 8-neighbourhood (see zhang_suen_thin): bool (2, 256),
    [sub-iteration, code] with code = sum_j P_(j+2) 2^j over the neighbours P2..P9 in
    neighbour_offsets' order."""
    table = np.zeros((2, 256), np.bool_)
    p = np.empty(8, np.int64)
    for code in range(256):
        b = 0
        for j in range(8):
            p[j] = (code >> j) & 1
            b += p[j]
        if b < 3 or b > 6:
            continue
        a = 0
        for j in range(8):
            if p[j] == 0 and p[(j + 1) % 8] == 1:
                a += 1
        if a != 1:
            continue
        table[0, code] = p[0] * p[2] * p[4] == 0 and p[2] * p[4] * p[6] == 0
        table[1, code] = p[0] * p[2] * p[6] == 0 and p[0] * p[4] * p[6] == 0
    return table


@njit(cache=True)
def zhang_suen_thin(mask):
    """Zhang-Suen thinning (Zhang & Suen 1984, CACM 27(3)) with Lu & Wang's correction (1986,
    CACM 29(3)) of a binary image.

    mask: (H, W) uint8, nonzero = foreground; its outermost rows and columns must be 0.
    Returns an (H, W) uint8 skeleton with values {0, 1}, about one pixel wide, 8-connected.

    With P2..P9 the 8 neighbours (clockwise from north), B = sum(P2..P9) and A the number of
    0 -> 1 transitions in the cyclic sequence P2, P3, ..., P9, P2, a foreground pixel is deleted
    in sub-iteration 1 when 3 <= B <= 6 (Zhang-Suen's 2 <= B erases two-pixel-thick diagonal
    strokes entirely), A == 1, P2*P4*P6 == 0 and P4*P6*P8 == 0, and in
    sub-iteration 2 when the last two conditions read P2*P4*P8 == 0 and P2*P6*P8 == 0
    (thinning_table); the two alternate until neither deletes a pixel. A sub-iteration decides
    every deletion on the image as it stood at its start, so the order of visits does not
    matter, and a pixel with no background neighbour (B = 8) is never deleted: only the
    outline's pixels are visited, and the foreground neighbours of each deleted pixel join
    them, so the cost scales with the outline times the stroke's half width, not with the
    area times it (the same skeleton as a scan of every foreground pixel, 2.5x faster on
    the renderer's silhouettes).
    """
    dr, dc = neighbour_offsets()
    table = thinning_table()
    img = (mask != 0).astype(np.uint8)
    listed = np.zeros(img.shape, np.uint8)
    fg_rows, fg_cols = foreground_pixels(img)
    # every pixel is listed at most once, so the foreground's size bounds the list
    rows = np.empty(fg_rows.shape[0], np.int64)
    cols = np.empty(fg_rows.shape[0], np.int64)
    kill = np.empty(fg_rows.shape[0], np.bool_)
    n = 0
    for i in range(fg_rows.shape[0]):
        r = fg_rows[i]
        c = fg_cols[i]
        for j in range(8):
            if img[r + dr[j], c + dc[j]] == 0:
                rows[n] = r
                cols[n] = c
                listed[r, c] = 1
                n += 1
                break
    changed = True
    while changed:
        changed = False
        for step in range(2):
            for i in range(n):
                code = 0
                for j in range(8):
                    code |= img[rows[i] + dr[j], cols[i] + dc[j]] << j
                kill[i] = table[step, code]
            for i in range(n):
                if kill[i]:
                    img[rows[i], cols[i]] = 0
                    changed = True
            visited = n
            for i in range(visited):
                if kill[i]:
                    for j in range(8):
                        r = rows[i] + dr[j]
                        c = cols[i] + dc[j]
                        if img[r, c] and not listed[r, c]:
                            listed[r, c] = 1
                            rows[n] = r
                            cols[n] = c
                            n += 1
            # the survivors and the newly listed, deleted pixels dropped
            m = 0
            for i in range(n):
                if i < visited and kill[i]:
                    continue
                rows[m] = rows[i]
                cols[m] = cols[i]
                m += 1
            n = m
    return img


@njit(cache=True)
def _bfs(skel, index, rows, cols, start, dist, parent, queue):
    """Breadth-first search over 8-connected skeleton pixels from pixel number ``start``.

    Fills dist (hops, -1 = unreached) and parent; returns the farthest pixel number.
    """
    dr, dc = neighbour_offsets()
    dist[:] = -1
    dist[start] = 0
    parent[start] = -1
    head = 0
    tail = 1
    queue[0] = start
    far = start
    while head < tail:
        i = queue[head]
        head += 1
        if dist[i] > dist[far]:
            far = i
        for j in range(8):
            rr = rows[i] + dr[j]
            cc = cols[i] + dc[j]
            if rr < 0 or cc < 0 or rr >= skel.shape[0] or cc >= skel.shape[1]:
                continue
            nb = index[rr, cc]
            if nb >= 0 and dist[nb] < 0:
                dist[nb] = dist[i] + 1
                parent[nb] = i
                queue[tail] = nb
                tail += 1
    return far


@njit(cache=True)
def skeleton_longest_path(skel):
    """Longest path of a skeleton graph (pixels = nodes, 8-neighbours = edges), by double sweep.

    skel: (H, W) uint8 skeleton, nonzero = skeleton pixel, one connected component expected
    (other components are ignored). A breadth-first search from any pixel ends at a tip u; a
    second search from u ends at the farthest tip v; the u -> v path (hop count, exact on a
    tree) is the hand's main stroke, and every branch off it (a spur) is pruned by construction.
    Returns an (n, 2) int64 array of (row, col) from u to v; n = 0 for an empty skeleton.
    """
    rows, cols = foreground_pixels(skel)
    n = rows.shape[0]
    index = np.full(skel.shape, -1, np.int64)
    for k in range(n):
        index[rows[k], cols[k]] = k
    if n == 0:
        return np.empty((0, 2), np.int64)
    dist = np.empty(n, np.int64)
    parent = np.empty(n, np.int64)
    queue = np.empty(n, np.int64)
    u = _bfs(skel, index, rows, cols, 0, dist, parent, queue)
    v = _bfs(skel, index, rows, cols, u, dist, parent, queue)
    m = dist[v] + 1
    out = np.empty((m, 2), np.int64)
    i = v
    for k in range(m - 1, -1, -1):
        out[k, 0] = rows[i]
        out[k, 1] = cols[i]
        i = parent[i]
    return out


@njit(cache=True)
def _parabola_rss(pts, lo, hi):
    """Residual sum of squares of the least-squares parabola v = c0 + c1 u + c2 u^2 through
    pts[lo:hi+1] ((n, 2) float64, pixels), in the points' principal-axis frame (u along the
    major axis of their scatter, v across it). Units: pixels squared."""
    n = hi - lo + 1
    mx = 0.0
    my = 0.0
    for i in range(lo, hi + 1):
        mx += pts[i, 0]
        my += pts[i, 1]
    mx /= n
    my /= n
    sxx = 0.0
    sxy = 0.0
    syy = 0.0
    for i in range(lo, hi + 1):
        dx = pts[i, 0] - mx
        dy = pts[i, 1] - my
        sxx += dx * dx
        sxy += dx * dy
        syy += dy * dy
    phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    cs = np.cos(phi)
    sn = np.sin(phi)
    scale = np.sqrt((sxx + syy) / n) + 1e-12  # u in units of the spread keeps the system conditioned
    # Normal equations of the fit: moments s_j = sum u^j, t_j = sum v u^j.
    s0 = float(n)
    s1 = s2 = s3 = s4 = 0.0
    t0 = t1 = t2 = 0.0
    vv = 0.0
    for i in range(lo, hi + 1):
        dx = pts[i, 0] - mx
        dy = pts[i, 1] - my
        u = (dx * cs + dy * sn) / scale
        v = -dx * sn + dy * cs
        u2 = u * u
        s1 += u
        s2 += u2
        s3 += u2 * u
        s4 += u2 * u2
        t0 += v
        t1 += v * u
        t2 += v * u2
        vv += v * v
    # Cramer's rule on [[s0 s1 s2] [s1 s2 s3] [s2 s3 s4]] c = t (numba's solve needs SciPy).
    det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2)
    if abs(det) < 1e-12 * s0 * s0 * s0:
        # Too few distinct points for a parabola: the residual about the mean line.
        return max(0.0, vv - t0 * t0 / s0)
    c0 = (t0 * (s2 * s4 - s3 * s3) - s1 * (t1 * s4 - s3 * t2) + s2 * (t1 * s3 - s2 * t2)) / det
    c1 = (s0 * (t1 * s4 - t2 * s3) - t0 * (s1 * s4 - s3 * s2) + s2 * (s1 * t2 - t1 * s2)) / det
    c2 = (s0 * (s2 * t2 - s3 * t1) - s1 * (s1 * t2 - t1 * s2) + t0 * (s1 * s3 - s2 * s2)) / det
    return max(0.0, vv - (c0 * t0 + c1 * t1 + c2 * t2))


@njit(cache=True)
def best_branch_split(pts, margin):
    """Split of a stroke into two branches: the index k in [margin, n-1-margin] minimising
    rss(pts[:k+1]) + rss(pts[k:]), rss being the residual of a least-squares parabola in each
    branch's principal-axis frame (``_parabola_rss``). A straight or smoothly curved finger fits
    a parabola; a corner (a V's vertex, the base of two fingers) does not, so k lands there.

    pts: (n, 2) float64 stroke points in order, pixels; margin: int >= 2. Returns k (int).
    """
    n = pts.shape[0]
    best = margin
    best_cost = np.inf
    for k in range(margin, n - margin):
        cost = _parabola_rss(pts, 0, k) + _parabola_rss(pts, k, n - 1)
        if cost < best_cost:
            best_cost = cost
            best = k
    return best


@njit(cache=True)
def _crossing_number(skel, r, c):
    """0 -> 1 transitions around pixel (r, c) in the cyclic 8-neighbourhood of a skeleton."""
    dr, dc = neighbour_offsets()
    h, w = skel.shape
    crossings = 0
    for j in range(8):
        r1 = r + dr[j]
        c1 = c + dc[j]
        r2 = r + dr[(j + 1) % 8]
        c2 = c + dc[(j + 1) % 8]
        on = 0 <= r1 < h and 0 <= c1 < w and skel[r1, c1] != 0
        on_next = 0 <= r2 < h and 0 <= c2 < w and skel[r2, c2] != 0
        if not on and on_next:
            crossings += 1
    return crossings


@njit(cache=True)
def _leads_on(skel, seen, r, c, rr, cc):
    """Whether a walk at (r, c) that steps to its skeleton neighbour (rr, cc), marking every
    neighbour of (r, c) seen, can step on from there: (rr, cc) has a skeleton neighbour that is
    not seen and not a neighbour of (r, c)."""
    dr, dc = neighbour_offsets()
    h, w = skel.shape
    for j in range(8):
        r2 = rr + dr[j]
        c2 = cc + dc[j]
        if (0 <= r2 < h and 0 <= c2 < w and skel[r2, c2] != 0 and not seen[r2, c2]
                and max(abs(r2 - r), abs(c2 - c)) > 1):
            return True
    return False


@njit(cache=True)
def walk_from_tip(skel, dist, start_r, start_c, drop, min_steps, max_steps):
    """Walk along a skeleton from a tip until the stroke narrows or branches.

    skel: (H, W) uint8 skeleton; dist: (H, W) float32 distance to the background (pixels);
    (start_r, start_c): a skeleton pixel, the tip the walk starts at; each step goes to the
    unvisited neighbour of largest dist (along the ridge) among those the walk can go on from
    (``_leads_on``; the ragged cut end of an arm leaves one-pixel hooks), if any. After
    min_steps steps the walk stops once dist falls below drop * (the largest dist met so far),
    or at a branch point: the pixel or one of its skeleton neighbours has a crossing number
    >= 3 (a step can pass a branch pixel diagonally). max_steps bounds the walk. Returns an
    (n, 2) int64 array of the visited (row, col), the last being the stop.
    """
    dr, dc = neighbour_offsets()
    h, w = skel.shape
    out = np.empty((max_steps + 1, 2), np.int64)
    seen = np.zeros((h, w), np.bool_)
    r, c = start_r, start_c
    out[0, 0] = r
    out[0, 1] = c
    seen[r, c] = True
    widest = dist[r, c]
    n = 1
    while n <= max_steps:
        nr = -1
        nc = -1
        best_leads_on = False
        branch = _crossing_number(skel, r, c) > 2
        for j in range(8):
            rr = r + dr[j]
            cc = c + dc[j]
            if not (0 <= rr < h and 0 <= cc < w) or skel[rr, cc] == 0:
                continue
            if _crossing_number(skel, rr, cc) > 2:
                branch = True
            if seen[rr, cc]:
                continue
            leads_on = _leads_on(skel, seen, r, c, rr, cc)
            if (nr < 0 or (leads_on and not best_leads_on)
                    or (leads_on == best_leads_on and dist[rr, cc] > dist[nr, nc])):
                nr = rr
                nc = cc
                best_leads_on = leads_on
        if branch and n > min_steps:
            break
        if nr < 0:
            break
        # Mark every neighbour seen: a diagonal step must not walk back round a corner.
        for j in range(8):
            rr = r + dr[j]
            cc = c + dc[j]
            if 0 <= rr < h and 0 <= cc < w:
                seen[rr, cc] = True
        r, c = nr, nc
        out[n, 0] = r
        out[n, 1] = c
        n += 1
        if dist[r, c] > widest:
            widest = dist[r, c]
        if n > min_steps and dist[r, c] < drop * widest:
            break
    return out[:n]


@njit(cache=True)
def prune_spurs(skel, dist, floor):
    """A copy of a skeleton without its spurs: the traces of bumps on a ragged outline.

    From every tip (crossing number 1) the trace follows the skeleton, orthogonal steps first,
    to the first junction (crossing number >= 3). A trace that reaches one in fewer than
    max(floor, dist at the junction) steps stays inside the stroke's inscribed disk there: a
    bump, not a branch, and its pixels (the junction's not) are removed. A finger leaves a palm
    or a hand's base by more than the radius there, so it stays. Every trace reads the skeleton
    it was given and writes only the copy, so the order of the tips does not matter.

    skel: (H, W) uint8 skeleton; dist: (H, W) float32 distance to the background (pixels);
    floor: the shortest trace kept at any junction (pixels). Returns (H, W) uint8.
    """
    dr, dc = neighbour_offsets()
    h, w = skel.shape
    out = skel.copy()
    rows, cols = foreground_pixels(skel)
    visited = np.zeros((h, w), np.int64)  # the trace's number (1 + index of its tip) where it has been
    trace = np.empty((rows.size, 2), np.int64)
    for t in range(rows.size):
        r, c = rows[t], cols[t]
        if _crossing_number(skel, r, c) != 1:
            continue
        mark = t + 1
        n = 0
        junction = False
        while True:
            visited[r, c] = mark
            if n > 0 and _crossing_number(skel, r, c) >= 3:
                junction = True
                break
            trace[n, 0] = r
            trace[n, 1] = c
            n += 1
            nr = -1
            nc = -1
            for j in (0, 2, 4, 6, 1, 3, 5, 7):  # orthogonal neighbours first: a corner's
                rr = r + dr[j]                  # diagonal is taken after its corner pixel
                cc = c + dc[j]
                if 0 <= rr < h and 0 <= cc < w and skel[rr, cc] != 0 and visited[rr, cc] != mark:
                    nr = rr
                    nc = cc
                    break
            if nr < 0:
                break
            r, c = nr, nc
        if junction and n < max(floor, dist[r, c]):
            for i in range(n):
                out[trace[i, 0], trace[i, 1]] = 0
    return out


@njit(cache=True)
def outline_tip(crop, end_x, end_y, dir_x, dir_y):
    """Where a stroke leaves the mask going on from its end point (end_x, end_y) [px, (x, y) =
    (col, row)] along (dir_x, dir_y), in half-pixel steps, and how far that is [px].

    crop: (H, W) uint8 {0, 1}. A step goes to the pixel nearest the next point (halves to even,
    as Python's round); the walk stops before a step that leaves the crop or the mask. Returns
    (x, y, travelled); a zero direction (norm below 1e-9) returns the end point and 0.
    """
    norm = np.hypot(dir_x, dir_y)
    if norm < 1e-9:
        return end_x, end_y, 0.0
    step_x = 0.5 * dir_x / norm
    step_y = 0.5 * dir_y / norm
    h, w = crop.shape
    x = end_x
    y = end_y
    travelled = 0.0
    for _ in range(2 * (h + w)):  # a straight walk leaves the crop within h + w pixels
        ahead_x = x + step_x
        ahead_y = y + step_y
        c = int(np.rint(ahead_x))
        r = int(np.rint(ahead_y))
        if not (0 <= r < h and 0 <= c < w) or crop[r, c] == 0:
            break
        x = ahead_x
        y = ahead_y
        travelled += 0.5
    return x, y, travelled
