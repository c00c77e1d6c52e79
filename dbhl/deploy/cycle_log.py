"""The deployment's cycle log: one JSON line per control cycle (state, observation, action,
command, timing) after a header line; flushed every cycle, so a killed controller leaves every
cycle but the one being written. `dbhl plot LOG` draws it."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from dbhl.errors import DbhlError
from dbhl.files import save_figure

LOG_FORMAT = "dbhl-deploy-log/1"


class CycleLog:
    def __init__(self, path: str | os.PathLike, header: dict[str, Any]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", buffering=1)  # noqa: SIM115 (held open, line-buffered)
        self._f.write(json.dumps({"format": LOG_FORMAT, **header}) + "\n")

    def write(self, record: dict[str, Any]) -> None:
        self._f.write(json.dumps(record, default=_plain) + "\n")

    def close(self) -> None:
        self._f.close()


def _plain(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return np.round(x.astype(np.float64), 6).tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"{type(x).__name__} is not JSON serializable")


def read_cycle_log(path: str | os.PathLike) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(header, cycles); a truncated last line (a killed controller) is skipped."""
    path = Path(path)
    if not path.is_file():
        raise DbhlError(f"no deployment log at {str(path)!r}")
    lines = path.read_text().splitlines()
    try:
        header = json.loads(lines[0]) if lines else {}
    except json.JSONDecodeError:
        header = {}
    if header.get("format") != LOG_FORMAT:
        raise DbhlError(f"{str(path)!r} is not a dbhl deployment log (format {LOG_FORMAT})")
    cycles = []
    for i, line in enumerate(lines[1:], start=2):
        try:
            cycles.append(json.loads(line))
        except json.JSONDecodeError:
            if i != len(lines):
                raise DbhlError(f"{str(path)!r} line {i} is not JSON") from None
    return header, cycles


def is_cycle_log(path: str | os.PathLike) -> bool:
    path = Path(path)
    if not path.is_file():
        return False
    with open(path) as f:
        first = f.readline()
    return LOG_FORMAT in first


def period_stats(cycles: list[dict[str, Any]], nominal: float) -> dict[str, float]:
    """Control-period figures (ms) over the cycles after the first."""
    periods = np.array([c["period_s"] for c in cycles[1:]]) * 1000
    if len(periods) == 0:
        return {}
    return {"nominal_ms": nominal * 1000, "mean_ms": float(periods.mean()),
            "p50_ms": float(np.percentile(periods, 50)),
            "p99_ms": float(np.percentile(periods, 99)), "max_ms": float(periods.max()),
            "cycles": len(cycles)}


def plot_cycle_log(path: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Timing, phases, commands and a few joints' targets against their measured angles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    header, cycles = read_cycle_log(path)
    if not cycles:
        raise DbhlError(f"{str(path)!r} has no cycles to plot")
    t = np.array([c["t"] for c in cycles])
    period = np.array([c["period_s"] for c in cycles]) * 1000
    compute = np.array([c["compute_s"] for c in cycles]) * 1000
    phases = list(dict.fromkeys(c["phase"] for c in cycles))
    phase_id = np.array([phases.index(c["phase"]) for c in cycles])
    motors = header.get("motors", [])
    joints = [i for i, n in enumerate(motors) if any(k in n for k in ("hip_pitch", "knee"))][:4]
    fig, ax = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    ax[0].plot(t[1:], period[1:], lw=0.8, label="period")
    ax[0].plot(t, compute, lw=0.8, label="compute")
    ax[0].axhline(header.get("control_dt", 0.02) * 1000, color="k", ls=":", lw=0.8)
    ax[0].set_ylabel("ms")
    ax[0].legend(loc="upper right")
    ax[0].set_title(f"deployment log {Path(path).name}")
    ax[1].step(t, phase_id, where="post")
    ax[1].set_yticks(range(len(phases)), phases)
    vel = np.array([c.get("velocity_command") or [np.nan] * 3 for c in cycles])
    for i, name in enumerate(("v_x", "v_y", "w_z")):
        ax[2].plot(t, vel[:, i], label=name)
    ax[2].set_ylabel("command")
    ax[2].legend(loc="upper right")
    q = np.array([c["q"] if c.get("q") else [np.nan] * len(motors) for c in cycles])
    target = np.array([c["target"] for c in cycles])
    for j in joints:
        line, = ax[3].plot(t, q[:, j], lw=0.8, label=motors[j])
        ax[3].plot(t, target[:, j], lw=0.8, ls="--", color=line.get_color())
    ax[3].set_ylabel("q (solid), target (dashed) rad")
    ax[3].set_xlabel("s")
    if joints:
        ax[3].legend(loc="upper right", fontsize=7)
    return save_figure(fig, out)
