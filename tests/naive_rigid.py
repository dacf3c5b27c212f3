"""Slow, obviously-correct twins of the rigid stage's kernels (tests only)."""

from __future__ import annotations

import math

import numpy as np


def link_dfs(points, start, goal, dist_thr, ang_thr, blocked=None, back=3):
    """Section 5.2.2 by the letter: a stack, closest admissible neighbour first, brute force."""
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    used = np.zeros(n, bool) if blocked is None else np.array(blocked, bool)
    used[goal] = False
    if start == goal:
        return [start]
    used[start] = True
    stack = [start]
    cos_thr = math.cos(ang_thr)
    while stack:
        b = stack[-1]
        a = stack[-1 - back] if len(stack) > back else stack[0]
        ab = pts[b] - pts[a]
        d = np.linalg.norm(pts - pts[b], axis=1)
        order = sorted(range(n), key=lambda j: (d[j], j))
        nxt = None
        for c in order:
            if c == b:
                continue
            if d[c] >= dist_thr:
                break
            if c == goal:
                nxt = c
                break
            if used[c]:
                continue
            bc = pts[c] - pts[b]
            na, nc = np.linalg.norm(ab), np.linalg.norm(bc)
            if na > 0 and nc > 0 and ab @ bc / (na * nc) < cos_thr:
                continue
            nxt = c
            break
        if nxt == goal:
            return stack + [goal]
        if nxt is None:
            stack.pop()
        else:
            used[nxt] = True
            stack.append(nxt)
    return []


def step_along(path, origin, length):
    """First point of ``path`` at distance ``length`` from ``origin``, by fine subdivision."""
    p = np.asarray(path, float)
    for i in range(1, len(p)):
        for t in np.linspace(0, 1, 20001):
            q = p[i - 1] + t * (p[i] - p[i - 1])
            if np.linalg.norm(q - origin) >= length:
                return q
    return p[-1]
