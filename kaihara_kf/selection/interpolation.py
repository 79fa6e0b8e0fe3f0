"""Linear interpolation between keyframes: its per-frame error and prefix sums that give
the squared error of any span in O(points).

What ``logical`` and ``cover`` reconstruct is the root-relative positions of the drawn
body's points, (F, P, 3) metres (or a plain (F, D) signal, read as (F, D, 1)). Passes over
frames run in chunks of :data:`CHUNK` frames, so temporaries stay a few tens of MB on any
clip length.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CHUNK", "interpolation_error", "interpolation_distance", "mean_point_error", "PrefixSums",
           "AnchoredSpans", "centred_sums", "sse_of", "chunks"]

#: Frames per chunk of the passes over (F, P, 3) positions.
CHUNK = 32_768


def chunks(frames: np.ndarray):
    """``(start, frames[start:start + CHUNK])`` over ``frames``."""
    for s in range(0, frames.size, CHUNK):
        yield s, frames[s:s + CHUNK]


def interpolation_distance(x3: np.ndarray, keyframes: np.ndarray, frames: np.ndarray | None = None,
                           dtype=None) -> np.ndarray:
    """(len(frames), P) distance of each point from its linear interpolation between keyframes.

    ``x3`` (F, P, 3); ``frames`` (default: all) are the frames measured; ``dtype`` the
    precision of the positions in the sum (default x3's). Held before the first and after
    the last keyframe. Callers pass frames in chunks of :data:`CHUNK`.
    """
    keys = np.unique(np.asarray(keyframes, dtype=np.int64))
    t = np.arange(x3.shape[0]) if frames is None else frames
    i = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, keys.size - 1)
    j = np.minimum(i + 1, keys.size - 1)
    a, b = keys[i], keys[j]
    u = np.clip((t - a) / np.maximum(b - a, 1), 0.0, 1.0)[:, None, None]
    xt, xa, xb = x3[t], x3[a], x3[b]
    if dtype is not None:
        xt, xa, xb = xt.astype(dtype), xa.astype(dtype), xb.astype(dtype)
    diff = xt - xa
    diff -= u * (xb - xa)
    return np.sqrt(np.einsum("fpc,fpc->fp", diff, diff))


def interpolation_error(positions: np.ndarray, keyframes: np.ndarray) -> np.ndarray:
    """Per-frame error of linear interpolation between keyframes; (F,) float64, metres.

    Root-mean-square over points of the distance between each point and its value
    interpolated linearly between the neighbouring keyframes (held before the first
    and after the last). ``positions`` (F, P, 3) or (F, D) for a plain signal.
    """
    x = np.asarray(positions, dtype=np.float64)
    x = x if x.ndim == 3 else x[:, :, None]
    out = np.empty(x.shape[0])
    for s, t in chunks(np.arange(x.shape[0])):
        dist = interpolation_distance(x, keyframes, t)
        out[s:s + t.size] = np.sqrt(np.mean(dist * dist, axis=1))
    return out


def mean_point_error(x3: np.ndarray, keys: np.ndarray, weight: np.ndarray, step: int = 1) -> float:
    """Mean over weighted frames (every ``step``-th: 0, step, 2·step, …) and points of the
    interpolation distance (metres).

    Span by span on views of ``x3`` (no gathered copies), in chunks of :data:`CHUNK` frames:
    one read of the positions, whatever the count.
    """
    keys = np.unique(np.asarray(keys, dtype=np.int64))
    n = x3.shape[0]
    total = wsum = 0.0
    # (first frame, stop, keyframe before, keyframe after): held before the first and after the last
    segments = [(0, int(keys[0]) + 1, int(keys[0]), int(keys[0]))]
    segments += [(int(a) + 1, int(b) + 1, int(a), int(b)) for a, b in zip(keys[:-1], keys[1:])]
    segments.append((int(keys[-1]) + 1, n, int(keys[-1]), int(keys[-1])))
    for first, stop, a, b in segments:
        first = -(-first // step) * step
        for s in range(first, stop, CHUNK * step):
            f = slice(s, min(stop, s + CHUNK * step), step)
            w = weight[f]
            if not w.any():
                continue
            d = x3[f] - x3[a]
            if b != a:
                u = (np.arange(f.start, f.stop, step, dtype=np.float64) - a) / (b - a)
                d -= u[:, None, None] * (x3[b] - x3[a])
            total += float(np.sqrt(np.einsum("fpc,fpc->fp", d, d)).mean(axis=1) @ w)
            wsum += float(w.sum())
    return total / max(wsum, 1.0)


def _active_mean(x: np.ndarray, active: np.ndarray) -> np.ndarray:
    """``x[active].mean(axis=0)`` for (F, D) x without copying x: rows summed in order, in chunks."""
    acc = np.zeros((1, x.shape[1]))
    for _, rows in chunks(active):
        acc = np.add.reduce(np.concatenate([acc, x[rows]]), axis=0, keepdims=True)
    return acc[0] / active.size


class PrefixSums:
    """Exclusive prefix sums over frames of w, w·t, w·t², w·|x|² ((F+1,) each) and of w·x, w·t·x.

    x is (F, D) less ``mean`` (centred: smaller sums), never copied. The (D,)-wide sums
    w·x and w·t·x are kept only at the frames asked for (:meth:`need`, called by
    :meth:`span` and :meth:`held`), each new set in one chunked pass over x: memory
    linear in frames with a small constant instead of two (F+1, D) float64 tables.
    Rows are summed in frame order as ``np.cumsum`` does, so the values are the same.
    """

    def __init__(self, x: np.ndarray, w: np.ndarray, mean: np.ndarray | None = None):
        n = x.shape[0]
        self.xr, self.wf = x, w
        self.mean = np.zeros(x.shape[1]) if mean is None else mean
        self.t = np.arange(n, dtype=np.float64) - 0.5 * (n - 1)
        t = self.t

        def ex(a):
            out = np.zeros((n + 1,) + a.shape[1:])
            np.cumsum(a, axis=0, out=out[1:])
            return out

        xx = np.empty(n)
        for s, rows in chunks(np.arange(n)):
            xc = self.x(rows)
            xx[s:s + rows.size] = np.einsum("fd,fd->f", xc, xc)
        self.w0, self.w1, self.w2 = ex(w), ex(w * t), ex(w * t * t)
        self.xx = ex(w * xx)
        self.n = n
        self.rows = np.zeros(0, dtype=np.int64)
        self._x1 = self._x2 = np.zeros((0, x.shape[1]))

    def x(self, rows: np.ndarray) -> np.ndarray:
        """Centred x at frames ``rows``; (len(rows), D) float64."""
        return self.xr[rows] - self.mean

    def need(self, idx: np.ndarray) -> None:
        """Make the prefix sums at frames ``idx`` (0 … F) available: one pass for the new ones."""
        idx = np.asarray(idx, dtype=np.int64)
        pos = np.minimum(np.searchsorted(self.rows, idx), max(self.rows.size - 1, 0))
        missing = idx[self.rows[pos] != idx] if self.rows.size else idx
        if missing.size == 0:
            return
        new = np.unique(missing)
        d = self.xr.shape[1]
        x1, x2 = np.zeros((new.size, d)), np.zeros((new.size, d))
        c1, c2 = np.zeros(d), np.zeros(d)
        stop = int(new[-1])
        for s in range(0, stop, CHUNK):
            e = min(s + CHUNK, stop)
            xc = self.x(np.arange(s, e))
            a1 = self.wf[s:e, None] * xc
            a2 = (self.wf[s:e] * self.t[s:e])[:, None] * xc
            a1[0] += c1  # carry first, then the chunk in order: the sums np.cumsum gives
            a2[0] += c2
            np.cumsum(a1, axis=0, out=a1)
            np.cumsum(a2, axis=0, out=a2)
            lo, hi = np.searchsorted(new, [s + 1, e + 1])
            x1[lo:hi], x2[lo:hi] = a1[new[lo:hi] - s - 1], a2[new[lo:hi] - s - 1]
            c1, c2 = a1[-1].copy(), a2[-1].copy()
        rows = np.concatenate([self.rows, new])
        order = np.argsort(rows, kind="stable")
        self.rows = rows[order]
        self._x1, self._x2 = np.concatenate([self._x1, x1])[order], np.concatenate([self._x2, x2])[order]

    def x1(self, idx: np.ndarray) -> np.ndarray:
        """Prefix sum at frames ``idx``, all made available by :meth:`need` before."""
        return self._x1[np.searchsorted(self.rows, idx)]

    def x2(self, idx: np.ndarray) -> np.ndarray:
        """Prefix sum at frames ``idx``, all made available by :meth:`need` before."""
        return self._x2[np.searchsorted(self.rows, idx)]

    def span(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Weighted squared error of interpolating x linearly from frame a to b, over a < f < b."""
        lo = a + 1
        s0, s1, s2 = self.w0[b] - self.w0[lo], self.w1[b] - self.w1[lo], self.w2[b] - self.w2[lo]
        sxx = self.xx[b] - self.xx[lo]
        self.need(np.concatenate([lo, b]))
        sx, stx = self.x1(b) - self.x1(lo), self.x2(b) - self.x2(lo)
        xa, xb = self.x(a), self.x(b)
        v = xb - xa
        ta = self.t[a]
        length = (b - a).astype(np.float64)
        sux = stx - ta[:, None] * sx  # Σ w u x with u = t − t_a
        su = s1 - ta * s0
        suu = s2 - 2.0 * ta * s1 + ta * ta * s0
        dot = lambda p, q: np.einsum("nd,nd->n", p, q)  # noqa: E731
        sse = (sxx - 2.0 * dot(xa, sx) - 2.0 / length * dot(v, sux) + dot(xa, xa) * s0
               + 2.0 / length * dot(xa, v) * su + dot(v, v) / length**2 * suu)
        return np.maximum(sse, 0.0)

    def held(self, c: np.ndarray):
        """Squared error of holding x[c] over the frames before c (head) and after c (tail)."""
        xc = self.x(c)
        n = self.n
        self.need(np.concatenate([c, c + 1, [n]]))
        nn = np.einsum("nd,nd->n", xc, xc)
        head = self.xx[c] - 2.0 * np.einsum("nd,nd->n", xc, self.x1(c)) + nn * self.w0[c]
        tail = ((self.xx[n] - self.xx[c + 1]) - 2.0 * np.einsum("nd,nd->n", xc, self.x1(np.array([n])) - self.x1(c + 1))
                + nn * (self.w0[n] - self.w0[c + 1]))
        return np.maximum(head, 0.0), np.maximum(tail, 0.0)


class AnchoredSpans:
    """Span errors between the frames of one sorted set ``c`` (M,), offset by offset.

    The (D,)-wide values at ``c`` are gathered once; the spans from ``c[i]`` to ``c[i+o]``
    are then row-wise products of shifted views, the span formula of :meth:`PrefixSums.span`
    expanded so that no (M, D) temporary is made per offset.
    """

    def __init__(self, sums: PrefixSums, c: np.ndarray):
        c = np.asarray(c, dtype=np.int64)
        sums.need(np.concatenate([c, c + 1]))
        self.c, self.t = c, sums.t[c]
        xc = sums.x(c)
        p1, p2 = sums.x1(c + 1), sums.x2(c + 1)  # prefix sums after a span's start
        q1, q2 = sums.x1(c), sums.x2(c)  # ... up to its end
        self.xc, self.p1, self.p2, self.q1, self.q2 = xc, p1, p2, q1, q2
        self.w_lo = [sums.w0[c + 1], sums.w1[c + 1], sums.w2[c + 1], sums.xx[c + 1]]
        self.w_hi = [sums.w0[c], sums.w1[c], sums.w2[c], sums.xx[c]]
        self.nn, self.ap1, self.ap2 = _rowdot(xc, xc), _rowdot(xc, p1), _rowdot(xc, p2)
        self.bq1, self.bq2 = _rowdot(xc, q1), _rowdot(xc, q2)

    def offset(self, o: int) -> np.ndarray:
        """(M − o,) weighted squared error of the spans from ``c[i]`` to ``c[i + o]``."""
        m = self.c.size
        i, j = slice(0, m - o), slice(o, m)
        s0, s1, s2, sxx = (hi[j] - lo[i] for hi, lo in zip(self.w_hi, self.w_lo))
        xc = self.xc
        a_sx = _rowdot(xc[i], self.q1[j]) - self.ap1[i]  # xa · Σ w x
        b_sx = self.bq1[j] - _rowdot(xc[j], self.p1[i])  # xb · Σ w x
        a_stx = _rowdot(xc[i], self.q2[j]) - self.ap2[i]  # xa · Σ w t x
        b_stx = self.bq2[j] - _rowdot(xc[j], self.p2[i])  # xb · Σ w t x
        ab = _rowdot(xc[i], xc[j])
        ta = self.t[i]
        length = (self.c[j] - self.c[i]).astype(np.float64)
        v_sux = (b_stx - a_stx) - ta * (b_sx - a_sx)  # v · Σ w u x with u = t − t_a, v = xb − xa
        su = s1 - ta * s0
        suu = s2 - 2.0 * ta * s1 + ta * ta * s0
        nn_a, nn_b = self.nn[i], self.nn[j]
        sse = (sxx - 2.0 * a_sx - 2.0 / length * v_sux + nn_a * s0 + 2.0 / length * (ab - nn_a) * su
               + (nn_b - 2.0 * ab + nn_a) / length**2 * suu)
        return np.maximum(sse, 0.0)


def _rowdot(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.einsum("nd,nd->n", p, q)


def centred_sums(x3: np.ndarray, active: np.ndarray, weight: np.ndarray) -> PrefixSums:
    """:class:`PrefixSums` of (F, P, 3) ``x3`` flattened to (F, 3P), centred on its mean over ``active``."""
    x = x3.reshape(x3.shape[0], -1)
    return PrefixSums(x, weight, _active_mean(x, active))


def sse_of(sums: PrefixSums, keys: np.ndarray) -> float:
    """Weighted squared interpolation error of sorted keyframes ``keys`` (K ≥ 1) over the clip."""
    head, tail = sums.held(keys[[0, -1]])
    return float(head[0] + tail[1] + (sums.span(keys[:-1], keys[1:]).sum() if keys.size > 1 else 0.0))
