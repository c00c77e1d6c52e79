"""Segments of a training run: one entry per `learn` call (a start or a resume), appended to
`segments.json` in the run directory, so a run grown by resuming keeps its own record — how many
iterations and env steps each part added, its wall time and throughput, how loaded the host was
(load average, CPU steal) and the code that trained it."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

from dbhl.files import write_json

SEGMENTS_FILE = "segments.json"


def cpu_times() -> tuple[float, float] | None:
    """(steal, total) jiffies of all CPUs from /proc/stat; None where there is none."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
    except OSError:
        return None
    values = [float(v) for v in fields[1:9]]
    return (values[7] if len(values) > 7 else 0.0), sum(values)


def code_version() -> str:
    """The git commit of the dbhl source tree (with `+dirty` for local changes), else the
    installed package version."""
    here = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], check=True,
                                capture_output=True, text=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--", "dbhl"],
                               check=True, capture_output=True, text=True, timeout=5).stdout
        return commit + ("+dirty" if dirty.strip() else "")
    except (OSError, subprocess.SubprocessError):
        from importlib.metadata import PackageNotFoundError, version

        try:
            return "dbhl " + version("dbhl")
        except PackageNotFoundError:
            return "unknown"


class SegmentClock:
    """Started at the beginning of a `learn` call; `finish` appends the segment's entry."""

    def __init__(self, iteration: int, env_steps: int, device: str) -> None:
        self.start = {"start_iteration": iteration, "start_env_steps": env_steps,
                      "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "device": device}
        self._t0 = time.monotonic()
        self._cpu0 = cpu_times()
        self._code = code_version()  # the code that was loaded, not what is on disk later

    def finish(self, run_dir: str | os.PathLike, iteration: int, env_steps: int,
               stopped_by: str) -> dict[str, Any]:
        wall = time.monotonic() - self._t0
        steps = env_steps - self.start["start_env_steps"]
        entry: dict[str, Any] = {
            **self.start, "end_iteration": iteration, "end_env_steps": env_steps,
            "env_steps": steps, "wall_minutes": round(wall / 60, 2),
            "env_steps_per_s": round(steps / wall, 1) if wall > 0 else None,
            "stopped_by": stopped_by, "code": self._code,
            "host": {"cpus": os.cpu_count(), "machine": platform.machine()}}
        cpu1 = cpu_times()
        if self._cpu0 is not None and cpu1 is not None and cpu1[1] > self._cpu0[1]:
            entry["host"]["steal"] = round((cpu1[0] - self._cpu0[0]) / (cpu1[1] - self._cpu0[1]),
                                           4)
        if hasattr(os, "getloadavg"):
            entry["host"]["load_avg_1_5_15"] = [round(v, 2) for v in os.getloadavg()]
        path = Path(run_dir) / SEGMENTS_FILE
        segments = read_segments(run_dir)
        if iteration > self.start["start_iteration"]:
            segments.append(entry)
            write_json(path, segments)
        return entry


def read_segments(run_dir: str | os.PathLike) -> list[dict[str, Any]]:
    path = Path(run_dir) / SEGMENTS_FILE
    if not path.is_file():
        return []
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        return []
    return data if isinstance(data, list) else []
