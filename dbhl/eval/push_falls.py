"""Which pushes the falls follow: a pushed setting's falls attributed to the kick before them.

A fall is put down to a push when it comes after that push, within `window_s`, and before the
world's next push; a push at or after the world's fall does not count. Each push is binned by
its lateral (|Δv_y|) and its forward (Δv_x) component over the push range, so a table shows the
share of the pushes of each size that a fall followed: on a path too narrow to step out on,
that is what separates a policy that loses its balance from one that walks too slowly. Kicks as
the rollout applied them also carry where the pelvis stood off the centreline when each landed
(`by_offset`): whether a robot falls because the kicks before left it near an edge, or because
the kick was too strong wherever it stood.
"""

from __future__ import annotations

import numpy as np

from dbhl.errors import DbhlError
from dbhl.eval.rollout import Push

FALL_WINDOW_S = 3.0  # s: a walking H1-2 that a push topples is down within ~1 s
NUM_BINS = 4
# m, |pelvis y| off the centreline when a kick lands: a robot the kicks before had left near
# an edge would fall more often than a centred one, if its place on the path mattered
OFFSET_EDGES = (0.0, 0.03, 0.06, 0.10)


def push_falls(push: Push, fall_time: np.ndarray, max_velocity: float, *,
               window_s: float = FALL_WINDOW_S, num_bins: int = NUM_BINS) -> dict:
    """`push` the kicks as the rollout applied them (`EpisodeBatch.pushes`: each at the control
    step it landed on), `fall_time` (N,) s (inf: never fell). Returns the counts as plain JSON
    types."""
    times = np.asarray(push.times, dtype=np.float64)
    delta_v = np.asarray(push.delta_v, dtype=np.float64)
    fall_time = np.asarray(fall_time, dtype=np.float64).reshape(-1)
    if times.ndim != 2 or delta_v.shape != (*times.shape, 2) or \
            fall_time.shape != (times.shape[1],) or \
            (push.offset is not None and np.shape(push.offset) != times.shape):
        raise DbhlError(f"pushes of shape {times.shape} / {delta_v.shape} do not match "
                        f"{fall_time.shape[0]} worlds' fall times")
    if max_velocity <= 0:
        raise DbhlError(f"max_velocity={max_velocity}; allowed: > 0")
    order = np.argsort(times, axis=0)  # each world's pushes in time order
    t = np.take_along_axis(times, order, 0)
    dv = np.take_along_axis(delta_v, order[..., None], 0)
    next_t = np.vstack([t[1:], np.full((1, t.shape[1]), np.inf)])
    applied = np.isfinite(t) & (t < fall_time[None])
    followed = applied & (fall_time[None] < np.minimum(next_t, t + window_s))
    vy, forward = dv[..., 1][applied], dv[..., 0][applied]
    lateral = np.abs(vy)
    fell = followed[applied]
    delay = np.broadcast_to(fall_time[None], t.shape)[followed] - t[followed]
    out = {}
    if push.offset is not None:
        y = np.take_along_axis(np.asarray(push.offset, dtype=np.float64), order, 0)[applied]
        strong = lateral >= max_velocity / 2
        out = {"by_offset": _by_offset(np.abs(y), strong, fell),
               "strong_toward_offset": _count(fell, strong & (vy * y > 0))}

    def binned(values: np.ndarray, low: float) -> list[dict]:
        edges = np.round(np.linspace(low, max_velocity, num_bins + 1), 6)
        idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, num_bins - 1)
        return [{"from": float(edges[i]), "to": float(edges[i + 1]), **_count(fell, idx == i)}
                for i in range(num_bins)]

    return {"window_s": float(window_s), "pushes": int(applied.sum()),
            "falls": int(np.isfinite(fall_time).sum()), "falls_after_a_push": int(fell.sum()),
            "median_s_to_fall": float(np.median(delay)) if delay.size else None,
            "by_lateral": binned(lateral, 0.0), "by_forward": binned(forward, -max_velocity),
            **out}


def _count(fell: np.ndarray, sel: np.ndarray) -> dict:
    """The kicks `sel` picks and the falls after them."""
    return {"pushes": int(sel.sum()), "falls_after": int(fell[sel].sum())}


def _by_offset(offset: np.ndarray, strong: np.ndarray, fell: np.ndarray) -> list[dict]:
    """Per bin of |y| at the kick (OFFSET_EDGES, the last one open): the kicks in the upper half
    of the lateral range and the rest, each with the falls after them."""
    edges = (*OFFSET_EDGES, np.inf)
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (offset >= lo) & (offset < hi)
        rows.append({"from": lo, "to": None if hi == np.inf else hi,
                     "strong": _count(fell, sel & strong), "weak": _count(fell, sel & ~strong)})
    return rows


def push_falls_table(entries: dict[str, dict]) -> str:
    """Markdown: per pushed setting, the share of the pushes of each lateral size and of each
    forward size (negative: against the walking direction) a fall followed (`entries` {setting
    name: push_falls(...)})."""
    first = next(iter(entries.values()))
    bins = [("by_lateral", "\\|Δv_y\\|"), ("by_forward", "Δv_x")]
    head = "| setting | falls after a push | " + " | ".join(
        f"{label} {b['from']:.2f}–{b['to']:.2f}" for key, label in bins for b in first[key]) + " |"
    width = sum(len(first[key]) for key, _ in bins)
    rows = [head, "|---|---:|" + "---:|" * width]
    for name, e in entries.items():
        cells = [f"{b['falls_after']}/{b['pushes']}" for key, _ in bins for b in e[key]]
        rows.append(f"| {name} | {e['falls_after_a_push']}/{e['falls']} | " +
                    " | ".join(cells) + " |")
    return "\n".join(rows)
