"""`dbhl deploy`'s loop: the controller at the policy's control rate on absolute deadlines
(cycle k starts at t0 + k * period; a late cycle shortens the wait, a cycle later than a whole
period is skipped and counted, so the loop never drifts).

Every cycle: the newest LowState that arrived (a bad CRC is dropped with a warning), the
controller's LowCmd, sealed with its CRC, sent (not in a dry run), one line in the cycle log.
The robot is never left without a command: before the first LowState the controller sends
damping; no LowState within `wait_s` ends the run with a one-line error after damping; Ctrl-C,
SIGTERM, an error or the remote's select send damping for `exit_damping_s` before exiting;
after the watchdog's damping, or a bad reading's (printed once, with the reading, and in the
cycle log), the loop keeps sending damping until stopped.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from dbhl.deploy.controller import Controller, Phase
from dbhl.deploy.cycle_log import CycleLog
from dbhl.deploy.messages import LowCmd, LowState
from dbhl.errors import DbhlError


@dataclass(frozen=True)
class LoopConfig:
    dry_run: bool = False  # compute and log commands, never send them
    log_path: str | None = None
    wait_s: float = 10.0  # for the first LowState
    exit_damping_s: float = 1.0  # damping sent this long before exiting
    max_s: float | None = None  # stop (with damping) after this long; None: until stopped
    poll_s: float = 0.004  # the last 4 ms before a deadline: poll the clock (20 % of a core)


class Transport:
    """What the loop needs of a link: the newest LowState (or None) and sending a LowCmd."""

    def __init__(self, receive: Callable[[], LowState | None],
                 send: Callable[[LowCmd], None], describe: str = "") -> None:
        self.receive, self.send, self.describe = receive, send, describe


def dds_transport(domain: int, interface: str) -> tuple[Transport, Callable[[], None]]:
    """The robot's topics over Cyclone DDS; returns (transport, close)."""
    from dbhl.deploy.dds import LOWCMD_TOPIC, LOWSTATE_TOPIC, DdsLink
    from dbhl.deploy.idl import IdlLowCmd, IdlLowState, cmd_to_idl, state_from_idl

    link = DdsLink(domain, interface, send_topic=LOWCMD_TOPIC, send_type=IdlLowCmd,
                   recv_topic=LOWSTATE_TOPIC, recv_type=IdlLowState, depth=1)

    def receive() -> LowState | None:
        msg = link.receive_latest()
        return None if msg is None else state_from_idl(msg)

    return (Transport(receive, lambda cmd: link.send(cmd_to_idl(cmd)),
                      f"domain {domain}, interface {interface}"), link.close)


def run_loop(controller: Controller, transport: Transport, cfg: LoopConfig,
             stop: threading.Event | None = None, *,
             clock: Callable[[], float] = time.monotonic,
             sleep: Callable[[float], None] = time.sleep) -> dict[str, Any]:
    """Run until stopped (signal, `stop`, select, max_s); returns counts and the exit reason.
    `clock` and `sleep` are injectable for tests."""
    stop = stop or threading.Event()
    restore_signals = stop_on_signals(stop)
    period = controller.policy.control_dt
    log = CycleLog(cfg.log_path, _header(controller, cfg)) if cfg.log_path else None
    stats = {"cycles": 0, "skipped": 0, "bad_crc": 0, "sent": 0, "exit": ""}
    for notice in controller.notices:  # e.g. a command the contract's ranges clip
        print(f"dbhl deploy: {notice}", file=sys.stderr)
    t0 = clock()
    k, last_start, exit_at = 0, None, None
    announced = False  # the damping reason of a fault, printed once

    def one_cycle(state: LowState | None, start: float, stopping: bool) -> None:
        nonlocal last_start, announced
        now = start - t0
        cmd = controller.stop(now) if stopping else controller.cycle(state, now)
        if controller.fault is not None and not announced:
            print(f"dbhl deploy: damping: {controller.damping_reason}: {controller.fault}",
                  file=sys.stderr)
            announced = True
        cmd.pack()  # seals cmd.crc
        if not cfg.dry_run:
            transport.send(cmd)
            stats["sent"] += 1
        stats["cycles"] += 1
        if log is not None:
            log.write(_record(controller, cmd, state, now, start - (last_start or start),
                              clock() - start, start - (t0 + k * period)))
        last_start = start

    try:
        while True:
            start = clock()
            state = transport.receive()
            if state is not None and not state.crc_ok():
                stats["bad_crc"] += 1
                if stats["bad_crc"] in (1, 10, 100) or stats["bad_crc"] % 1000 == 0:
                    print(f"dbhl deploy: warning: LowState with a bad CRC dropped "
                          f"({stats['bad_crc']} so far)", file=sys.stderr)
                state = None
            stopping = stop.is_set() or (cfg.max_s is not None and start - t0 >= cfg.max_s)
            one_cycle(state, start, stopping)
            if controller.last_state is None and start - t0 > cfg.wait_s:
                stats["exit"] = "no_lowstate"
                raise DbhlError(f"no LowState on rt/lowstate ({transport.describe}) within "
                                f"{cfg.wait_s:g} s: is the robot (or `dbhl sim-robot`) running "
                                f"on that domain and interface?")
            ending = stopping or (controller.phase is Phase.DAMPING
                                  and controller.damping_reason == "select")
            if ending and exit_at is None:
                exit_at = start + cfg.exit_damping_s
                stats["exit"] = "stop" if stopping else "select"
            if exit_at is not None and start >= exit_at:
                break
            k += 1
            deadline = t0 + k * period
            late = clock() - deadline
            if late > 0:  # a whole period behind: skip to the next deadline still ahead
                skip = math.floor(late / period) + 1
                k += skip
                stats["skipped"] += skip
                deadline = t0 + k * period
            _wait_until(deadline, cfg.poll_s, clock, sleep)
    except BaseException:
        _damp(controller, transport, cfg, t0, clock, sleep)
        raise
    finally:
        restore_signals()
        if log is not None:
            log.close()
    stats["damping_reason"] = controller.damping_reason
    stats["fault"] = controller.fault
    return stats


def _wait_until(deadline: float, poll_s: float, clock: Callable[[], float],
                sleep: Callable[[float], None]) -> None:
    """Sleep to `poll_s` before the deadline, then poll the clock (yielding the CPU): on a
    virtual machine a sleeping CPU is woken late, ms at times (docs/deploy.md, Measured: the
    period's p99 22-28 ms sleeping to the deadline, 20.2-21.0 ms polling the last 4 ms)."""
    remaining = deadline - clock()
    if remaining > poll_s:
        sleep(remaining - poll_s)
    while deadline - clock() > 0:
        sleep(0)


def _damp(controller: Controller, transport: Transport, cfg: LoopConfig, t0: float,
          clock: Callable[[], float], sleep: Callable[[float], None]) -> None:
    """An error: damping for exit_damping_s (best effort) before the error surfaces."""
    if cfg.dry_run:
        return
    end = clock() + cfg.exit_damping_s
    try:
        while clock() < end:
            cmd = controller.stop(clock() - t0)
            cmd.pack()
            transport.send(cmd)
            sleep(controller.policy.control_dt)
    except Exception:  # the link itself failed: nothing more can be sent
        pass


def _header(controller: Controller, cfg: LoopConfig) -> dict[str, Any]:
    p = controller.policy
    return {"policy": p.describe(), "motors": p.motor_names, "control_dt": p.control_dt,
            "dry_run": cfg.dry_run, "watchdog_s": controller.cfg.watchdog_s,
            "command": controller.cfg.command, "stick_scale": controller.cfg.stick_scale,
            "range_margin": controller.cfg.range_margin, "notices": controller.notices,
            "started": time.time()}


def _record(controller: Controller, cmd: LowCmd, state: LowState | None, now: float,
            period_s: float, compute_s: float, late_s: float) -> dict[str, Any]:
    n, s = controller.n, controller.last_state
    rec: dict[str, Any] = {
        "t": now, "period_s": period_s, "compute_s": compute_s, "late_s": late_s,
        "phase": controller.phase.value, "fresh": state is not None,
        "tick": s.tick if s is not None else 0,
        "state_age_s": now - controller.last_state_time if s is not None else None,
        "target": [m.q for m in cmd.motor_cmd[:n]], "kp": [m.kp for m in cmd.motor_cmd[:n]],
        "kd": [m.kd for m in cmd.motor_cmd[:n]], "crc": cmd.crc,
        "mode_machine": cmd.mode_machine,
    }
    if controller.phase is Phase.DAMPING:
        rec.update(damping_reason=controller.damping_reason, fault=controller.fault)
    if s is not None:
        rec.update(q=[m.q for m in s.motor_state[:n]], dq=[m.dq for m in s.motor_state[:n]],
                   imu_quat=list(s.quaternion), imu_gyro=list(s.gyroscope))
    if controller.last_obs is not None:
        rec.update(obs=controller.last_obs, action=controller.last_action[0],
                   velocity_command=controller.last_velocity_command)
    return rec


def stop_on_signals(stop: threading.Event) -> Callable[[], None]:
    """Ctrl-C and SIGTERM set `stop` (the loop then damps and exits); returns a function that
    puts the previous handlers back."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return restore
