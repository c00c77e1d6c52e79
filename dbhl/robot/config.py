"""Choices made when turning the figures into a simulation model (not in the figures)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RobotModelConfig:
    # No source gives per-motor reflected inertia for the H1-2; 0.01 kg·m² on every joint is the
    # value of Unitree's own sim-to-sim MJCF and keeps the light wrist/ankle links stable under
    # their PD gains at dt 0.005 (ω·dt = sqrt(kp/I)·dt < 0.5 for every joint).
    armature: float = 0.01
    # Passive damping and dry friction: none beyond the PD's kv (the PD damping is the motor's).
    damping: float = 0.0
    frictionloss: float = 0.0
    # Collision primitives on legs, torso and arms (for the collision penalty / falls); the soles
    # always collide. Self-collision is off: robot geoms never collide with each other.
    body_collision: bool = True
    self_collision: bool = False
    # The two legs' shapes (thigh, shank, foot) collide with each other, so a swing foot cannot
    # pass through the stance foot. Off by default: the policies trained so far never felt it.
    leg_collision: bool = False
    # Distance sensors between every left-leg and right-leg collision shape (LEG_GAP_PREFIX in
    # dbhl.robot.build): MuJoCo's signed distance, negative where they overlap. For measuring
    # (`dbhl eval --leg-gap`), not read by the task.
    leg_gap_sensors: bool = False
    foot_friction: float = 1.0
    # MuJoCo's native actuator delay reads ctrl from a history of past samples; room for a delay
    # of up to delay_samples - 2 physics steps (20 ms at dt 0.005). The delay itself is 0 here
    # and set per world by the domain randomization (model field actuator_delay).
    delay_samples: int = 6
    timestep: float = 0.005
    integrator: str = "implicitfast"  # implicit in the PD's kv: stable at dt 0.005
