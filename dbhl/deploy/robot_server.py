"""`dbhl sim-robot`: the simulated H1-2 in real time on DDS. Each LowState period: take the
LowCmds that arrived, step the physics one period, publish the LowState, sleep to the next
absolute deadline (a slow period is not made up for by a short one: the simulation then runs
slower than real time and the stats say so). Stats go to a JSON file twice a second
(atomically), so a killed process leaves its last figures. A thread writes them: one atomic
write (its fsync) took 8-14 ms (median), up to 36 ms, on a shared 2-vCPU VM beside a training
run, time the 4 ms loop cannot lose. `max_state_gap_ms` in the stats is the longest wall time
between two LowStates: what the controller's watchdog (0.1 s by default) sees of this process."""

from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbhl.deploy.dds import LOWCMD_TOPIC, LOWSTATE_TOPIC, DdsLink
from dbhl.deploy.loop import stop_on_signals
from dbhl.deploy.simrobot import SimRobot
from dbhl.files import write_json
from dbhl.robot.build import ROOT

STATS_EVERY_S = 0.5
VIDEO_FPS = 25


@dataclass(frozen=True)
class ServeConfig:
    domain: int = 1
    interface: str = "lo"
    duration_s: float | None = None  # None: until SIGINT/SIGTERM
    stats_path: str | None = None
    video: str | None = None  # rendered after the run from the recorded poses
    viewer: bool = False


def serve_sim_robot(robot: SimRobot, cfg: ServeConfig, stop: threading.Event | None = None
                    ) -> dict:
    """Run until `stop` is set, a signal arrives or `duration_s` of wall time has passed."""
    from dbhl.deploy.idl import IdlLowCmd, IdlLowState, cmd_from_idl, state_to_idl

    stop = stop or threading.Event()
    writer = StatsWriter(cfg.stats_path)
    restore_signals = stop_on_signals(stop)
    link = DdsLink(cfg.domain, cfg.interface, send_topic=LOWSTATE_TOPIC, send_type=IdlLowState,
                   recv_topic=LOWCMD_TOPIC, recv_type=IdlLowCmd, depth=16)
    viewer = _open_viewer(robot) if cfg.viewer else None
    poses, next_pose = [], 0.0
    period = robot.period
    start = time.monotonic()
    next_stats, last_sent, max_gap = start, start, 0.0
    k = 0
    try:
        while not stop.is_set():
            for msg in link.receive():
                robot.apply(cmd_from_idl(msg))
            with viewer.lock() if viewer is not None else contextlib.nullcontext():
                robot.advance()
            link.send(state_to_idl(robot.state()))
            k += 1
            now = time.monotonic()
            max_gap = max(max_gap, now - last_sent)
            last_sent = now
            if cfg.video and robot.data.time >= next_pose:
                poses.append(robot.data.qpos.copy())
                next_pose += 1.0 / VIDEO_FPS
            if viewer is not None and k % 8 == 0:
                viewer.show(robot.data, None)
            if now >= next_stats:
                writer.put(_stats(robot, now - start, max_gap))
                next_stats = now + STATS_EVERY_S
            if cfg.duration_s is not None and now - start >= cfg.duration_s:
                break
            time.sleep(max(0.0, start + k * period - time.monotonic()))
    finally:
        restore_signals()
        result = _stats(robot, time.monotonic() - start, max_gap)
        link.close()
        if viewer is not None:
            viewer.close()
        writer.close(result)  # may raise a write's error: after the link and viewer are closed
        if cfg.video and poses:
            _render(robot, np.array(poses), cfg.video)
    return result


def _stats(robot: SimRobot, wall_s: float, max_gap_s: float) -> dict:
    s = robot.stats
    return {**s.as_dict(), "wall_time_s": wall_s,
            "real_time_factor": s.sim_time_s / wall_s if wall_s > 0 else 0.0,
            "state_rate_hz": s.states_published / wall_s if wall_s > 0 else 0.0,
            "max_state_gap_ms": 1e3 * max_gap_s,
            "track": robot.cfg.track, "timestep": robot.cfg.timestep,
            "mode_machine": robot.cfg.mode_machine, "hoisted": robot.cfg.hoisted}


class StatsWriter:
    """Writes the newest stats handed to it from its own thread (the file I/O releases the GIL),
    so the real-time loop only hands over a dict; a snapshot not yet written when a newer one
    comes is dropped. A write's error is raised by `close`, which writes the final stats from the
    caller's thread (`dbhl sim-robot` checks the path's directory before the run)."""

    def __init__(self, path: str | None) -> None:
        self.path = path
        self._newest: dict | None = None
        self._ready = threading.Condition()
        self._closed = False
        self._error: OSError | None = None
        self._thread = threading.Thread(target=self._run, daemon=True, name="sim-robot stats")
        if path:
            self._thread.start()

    def put(self, stats: dict) -> None:
        with self._ready:
            self._newest = stats
            self._ready.notify()

    def _run(self) -> None:
        while True:
            with self._ready:
                while self._newest is None and not self._closed:
                    self._ready.wait()
                if self._closed:
                    return
                stats, self._newest = self._newest, None
            try:
                write_json(self.path, stats)
            except OSError as err:  # e.g. the disk filled: reported by close, not in this thread
                self._error = err
                return

    def close(self, final: dict) -> None:
        with self._ready:
            self._closed = True
            self._ready.notify()
        if self.path:
            self._thread.join()
            if self._error is not None:
                raise self._error
            write_json(self.path, final)


def _open_viewer(robot: SimRobot):
    from dbhl.viz.sinks import ViewerSink

    return ViewerSink(robot.model, robot.data, pelvis_id=robot.model.body(ROOT).id)


def _render(robot: SimRobot, poses: np.ndarray, path: str) -> None:
    import mujoco

    from dbhl.viz.sinks import VideoSink

    data = mujoco.MjData(robot.model)
    sink = VideoSink(robot.model, Path(path), fps=VIDEO_FPS, width=640, height=480,
                     pelvis_id=robot.model.body(ROOT).id)
    try:
        for qpos in poses:
            data.qpos[:] = qpos
            mujoco.mj_forward(robot.model, data)
            sink.show(data, None)
    finally:
        sink.close()
