"""Copy the H1-2 figures dbhl needs from an H1-2 figures file into dbhl/robot/data/h1_2.json.

    python scripts/extract_h1_2_figures.py PATH/TO/h1_2_figures.json

The figures file does not ship with dbhl (its output does): a JSON compilation of Unitree's
public sources — unitreerobotics/unitree_ros `h1_2_handless` URDF/MJCF (bodies, joints,
inertials, mesh extents, collision primitives), unitree_mujoco and unitree_rl_gym's H1-2 configs
(gains, default angles) — with the keys read below. Numbers are copied, never edited; only the
28 body links of the handless robot are kept.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "dbhl" / "robot" / "data" / "h1_2.json"
SKIPPED_GROUPS = {"left_hand", "right_hand", "sensor_or_cosmetic_frame"}


def mirror_y(values: list[float]) -> list[float]:
    out = list(values)
    for i in range(1, len(out), 3):
        out[i] = -out[i]
    return out


def main(src: str) -> None:
    d = json.loads(Path(src).read_text())
    control = {c["joint"]: c for c in d["control"]["controlled_joints_per_joint"]}
    wrist = {c["joint"]: c for c in d["control"]["uncontrolled_wrist_hold_gains"]}
    links = []
    for b in d["bodies"]:
        if b["group"] in SKIPPED_GROUPS:
            continue
        j = b["joint"]
        link = {
            "name": b["name"],
            "group": b["group"],
            "parent": b["parent"],
            "inertial": {
                "mass": b["inertial"]["mass"],
                "com": b["inertial"]["com"],
                "urdf_inertia": b["inertial"]["urdf_inertia"],
            },
            "mesh_aabb": {"min": b["mesh"]["aabb_min"], "max": b["mesh"]["aabb_max"]},
        }
        if b["parent"] is not None:
            link["joint"] = {
                "name": j["name"],
                "origin_xyz": j["origin_xyz"],
                "origin_quat_wxyz": j["origin_quat_wxyz_from_rpy"],
                "axis": j["axis"],
                "range": j["range"],
                "effort_limit": j["effort_limit"],
                "velocity_limit": j["velocity_limit"],
            }
            gains = control.get(j["name"]) or wrist[j["name"]]
            link["joint"]["kp"] = gains["kp"]
            link["joint"]["kd"] = gains["kd"]
            link["joint"]["default_angle"] = gains.get("default_angle", gains.get("target"))
            link["joint"]["gain_source"] = gains["source" if "source" in gains else "gain_source"]
        links.append(link)

    pa = d["collision"]["primitive_approximations"]
    feet = d["collision"]["feet"]
    cap = "covering_capsule_left"
    collision = {
        "note": "primitive stand-ins derived from the official meshes (figures file); left side, "
        "right side mirrors y",
        "pelvis": pa["pelvis"]["aabb_box"],
        "hip_roll_link": pa["thigh_hip_roll_link"][cap],
        "knee_link": pa["shank_knee_link"]["covering_capsule"],
        "torso_link": pa["torso_link"]["boxes_from_mesh_slices"],
        "shoulder_roll_link": pa["shoulder_roll_link"][cap],
        "shoulder_yaw_link": pa["upper_arm_shoulder_yaw_link"][cap],
        "elbow_link": pa["forearm_elbow_link"][cap],
        "sole_box": feet["suggested_box"],
        "sole": {k: feet["sole"][k] for k in ("plane_z", "length", "width", "x_range", "y_range",
                                             "centre_xy")},
    }
    totals = d["totals"]
    out = {
        "source": "extracted by scripts/extract_h1_2_figures.py from an H1-2 figures file "
        "(h1_2_figures.json; numbers from unitreerobotics/unitree_ros h1_2_handless, "
        "unitree_rl_gym h1_2 config)",
        "conventions": {k: d["conventions"][k] for k in ("units", "world", "quaternion",
                                                         "urdf_inertia", "joint_axis")},
        "controlled_joints_21": [c["joint"] for c in d["controlled_joints_21"]],
        "sdk_motor_order_27": d["sdk_motor_order_27"],
        "links": links,
        "collision": collision,
        "imu_in_torso": totals["segment_lengths"]["imu_in_torso"],
        "imu_noise": {"gyro": 5e-4, "accelerometer": 1e-2},
        "mass_total": totals["mass_total_handless_27dof"],
        "standing_pelvis_height": totals["standing_pelvis_height"]["rl_gym_default_pose"],
        "zero_pose_pelvis_height": totals["standing_pelvis_height"]["zero_pose_straight_legs"],
        "com_height_default_pose":
            totals["standing_pelvis_height"]["com_height_rl_gym_default_pose"],
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {OUT} ({len(links)} links)")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python scripts/extract_h1_2_figures.py PATH/TO/h1_2_figures.json")
    main(sys.argv[1])
