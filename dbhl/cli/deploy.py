"""`dbhl deploy` (an exported policy on the robot over DDS) and `dbhl sim-robot` (a simulated
H1-2 speaking the same messages)."""

from __future__ import annotations

import argparse
import json
import sys

from dbhl.errors import DbhlError


def add_parsers(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser(
        "deploy", help="run an exported policy on an H1-2 (or `dbhl sim-robot`) over DDS",
        description="Unitree's safety sequence: wait for LowState -> zero torque until start -> "
        "2 s to the default pose -> hold until A -> policy -> select/Ctrl-C -> damping and exit. "
        "Plus: a watchdog (no fresh LowState for --watchdog s -> damping), joint-range and "
        "torque clamps, the contract check, a dry run and a cycle log (`dbhl plot LOG`). "
        "On the robot: hoisted, zero-torque mode, L2+R2 (debug mode), domain 0 on the wired "
        "interface.")
    d.add_argument("--policy", required=True, help="a directory with policy.onnx + policy.json")
    d.add_argument("--interface", required=True, help="network interface (robot: the wired "
                   "one, e.g. eth0; a simulated robot on this host: lo)")
    d.add_argument("--domain", type=int, default=0, help="DDS domain (robot 0, sim-robot 1)")
    d.add_argument("--command", type=float, nargs=3, metavar=("VX", "VY", "WZ"), default=None,
                   dest="velocity_command",
                   help="fixed velocity command (default: the remote's sticks, [ly, -lx, -rx] "
                   "times --stick-scale)")
    d.add_argument("--stick-scale", type=float, nargs=3, default=(0.5, 0.2, 0.5),
                   metavar=("VX", "VY", "WZ"), help="command at full stick (default 0.5 0.2 0.5)"
                   "; commands are clipped to the contract's ranges (said once at start)")
    d.add_argument("--range-margin", type=float, default=0.03, metavar="RAD",
                   help="how far past each joint's range a target may lie (default 0.03 rad; "
                   "at most 0.5). The former dbhl-cpu policy needs 0.3 (its ankle targets)")
    d.add_argument("--no-heading-hold", action="store_true",
                   help="yaw rate straight from the right stick instead of the contract's "
                   "heading rule (hold the yaw at release, the stick turns it; what the policy "
                   "was trained and evaluated with — without it the shipped policy drifts in "
                   "yaw)")
    d.add_argument("--unverified-contract", action="store_true",
                   help="run an ONNX file that carries no copy of its contract: policy.json is "
                   "then NOT checked against it")
    d.add_argument("--imu-at-pelvis", action="store_true",
                   help="a contract without an 'imu' entry: read the IMU as the pelvis's "
                   "(wrong on an H1-2, whose IMU is on the torso)")
    d.add_argument("--watchdog", type=float, default=0.1, help="seconds without a fresh "
                   "LowState before damping (default 0.1)")
    d.add_argument("--wait", type=float, default=10.0, help="seconds to wait for the first "
                   "LowState (default 10)")
    d.add_argument("--dry-run", action="store_true", help="compute and log, never send")
    d.add_argument("--log", default=None, help="cycle log (JSON lines) to write")
    d.add_argument("--max-seconds", type=float, default=None, help="stop (damping) after this")
    d.add_argument("--poll-ms", type=float, default=4.0,
                   help="poll the clock for the last ms before each deadline instead of sleeping "
                   "(default 4: steadier periods for ~20 %% of a core; 0: sleep only)")
    d.add_argument("--realtime", type=int, nargs="?", const=80, default=None, metavar="PRIO",
                   help="SCHED_FIFO at PRIO (default 80) where allowed: steadier periods on a "
                   "busy machine")
    d.set_defaults(func=deploy)

    s = sub.add_parser(
        "sim-robot", help="a simulated H1-2 on DDS: MuJoCo in real time, PD from rt/lowcmd, "
        "rt/lowstate at 250 Hz",
        description="Our H1-2 model in MuJoCo, stepped in real time. LowCmds with a bad CRC or "
        "a foreign mode_machine are dropped and counted. LowState carries tick, crc, "
        "mode_machine, the torso IMU and the motors; its wireless remote follows --remote. The "
        "pelvis hangs from a gantry until the script's release (never with --hoisted).")
    s.add_argument("--track", default="planar", help="planar (default) or a named track "
                   "(dbhl terrain --list)")
    s.add_argument("--domain", type=int, default=1)
    s.add_argument("--interface", default="lo")
    s.add_argument("--hoisted", action="store_true", help="never release the gantry")
    s.add_argument("--leg-collision", action="store_true",
                   help="the legs collide with each other (default: a swing foot passes "
                   "through the other foot, as in training and dbhl eval by default)")
    s.add_argument("--remote", default=None, help="remote script, e.g. '1:start 4:A 4:release "
                   "4.5:ly=1.0' (the default); times count from the first valid LowCmd")
    s.add_argument("--mode-machine", type=int, default=6)
    s.add_argument("--seconds", type=float, default=None, help="stop after this (default: "
                   "until Ctrl-C)")
    s.add_argument("--stats", default=None, help="JSON stats file, rewritten twice a second")
    s.add_argument("--video", default=None, help="an mp4 of the run, rendered when it ends")
    s.add_argument("--viewer", action="store_true", help="MuJoCo's passive viewer")
    s.add_argument("--realtime", type=int, nargs="?", const=70, default=None, metavar="PRIO",
                   help="SCHED_FIFO at PRIO (default 70) where allowed")
    s.set_defaults(func=sim_robot)


def deploy(args: argparse.Namespace) -> int:
    from dbhl.deploy.controller import Controller, DeployConfig
    from dbhl.deploy.cycle_log import period_stats, read_cycle_log
    from dbhl.deploy.dds import check_interface, require_dds
    from dbhl.deploy.loop import LoopConfig, dds_transport, run_loop
    from dbhl.runtime.policy import OnnxPolicy

    require_dds()
    check_interface(args.interface)
    for name in ("watchdog", "wait"):
        if getattr(args, name) <= 0:
            raise DbhlError(f"--{name} {getattr(args, name)} is out of range; allowed: > 0")
    if not 0 <= args.poll_ms < 20:
        raise DbhlError(f"--poll-ms {args.poll_ms} is out of range; allowed: 0 <= ms < 20")
    policy = OnnxPolicy(args.policy, unverified=args.unverified_contract,
                        imu_at_pelvis=args.imu_at_pelvis)
    if args.imu_at_pelvis:
        print("dbhl deploy: WARNING: --imu-at-pelvis: the IMU is read as the pelvis's, without "
              "the waist joint", file=sys.stderr)
    fixed = tuple(args.velocity_command) if args.velocity_command else None
    controller = Controller(policy, DeployConfig(watchdog_s=args.watchdog, command=fixed,
                                                 stick_scale=tuple(args.stick_scale),
                                                 range_margin=args.range_margin,
                                                 heading_hold=not args.no_heading_hold))
    if args.realtime is not None:
        from dbhl.deploy.realtime import request_realtime

        request_realtime(args.realtime, "dbhl deploy")  # before DDS starts its threads
    transport, close = dds_transport(args.domain, args.interface)
    try:
        stats = run_loop(controller, transport, LoopConfig(
            dry_run=args.dry_run, log_path=args.log, wait_s=args.wait, max_s=args.max_seconds,
            poll_s=args.poll_ms / 1000))
    finally:
        close()
    if args.log:
        _, cycles = read_cycle_log(args.log)
        stats["period"] = period_stats(cycles, policy.control_dt)
    print(json.dumps(stats))
    return 0


def sim_robot(args: argparse.Namespace) -> int:
    if args.video:
        from dbhl.viz.gl import choose_gl_backend

        choose_gl_backend()  # before mujoco is imported: egl when there is no display
    from dbhl.deploy.dds import check_interface, require_dds
    from dbhl.deploy.remote_script import DEFAULT_SCRIPT
    from dbhl.deploy.robot_server import ServeConfig, serve_sim_robot
    from dbhl.deploy.simrobot import SimRobot, SimRobotConfig

    require_dds()
    check_interface(args.interface)
    if args.video:
        from dbhl.viz.video import check_video_path

        check_video_path(args.video)
    if args.stats:
        from pathlib import Path

        from dbhl.files import check_writable_dir

        check_writable_dir(Path(args.stats).parent, "the directory of --stats")
    robot = SimRobot(SimRobotConfig(track=args.track, hoisted=args.hoisted,
                                    mode_machine=args.mode_machine,
                                    leg_collision=args.leg_collision,
                                    script=DEFAULT_SCRIPT if args.remote is None else args.remote))
    if args.realtime is not None:
        from dbhl.deploy.realtime import request_realtime

        request_realtime(args.realtime, "dbhl sim-robot")
    stats = serve_sim_robot(robot, ServeConfig(
        domain=args.domain, interface=args.interface, duration_s=args.seconds,
        stats_path=args.stats, video=args.video, viewer=args.viewer))
    print(json.dumps(stats))
    return 0
