"""Snapshots of a push test (the paper's Fig. 5): the robot at a few instants after a lateral
push, rendered offscreen with the zero-moment line (yellow), the support centre p_csp (green)
and its projection on the ZML (red)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import torch

from dbhl.files import save_figure
from dbhl.viz.camera import FollowView, follow, follow_camera
from dbhl.viz.overlay import ZML_HEIGHT, Markers
from dbhl.viz.sinks import make_renderer, render_frame

SNAPSHOT_TIMES = (0.1, 0.4, 0.8, 1.2, 1.8)  # s
SIDE_VIEW = FollowView(distance=3.2, azimuth=180.0, elevation=-12.0)  # from the front


def push_snapshots(runner, push, path: str | Path, *,
                   times: tuple[float, ...] = SNAPSHOT_TIMES, width: int = 320,
                   height: int = 400) -> Path:
    """One PNG of frames at `times`, from world 0 of `runner` (a sim-to-sim runner of one world,
    dbhl.eval.rollout.SimToSim) under `push` (e.g. dbhl.eval.rollout.single_push)."""
    from dbhl.task import zmp as zmp_lib

    model = runner.model
    data = mujoco.MjData(model)
    renderer = make_renderer(model, width, height)
    cam = follow_camera(SIDE_VIEW)
    pelvis = model.body("pelvis").id
    frames: list[np.ndarray] = []
    due = sorted(times)

    def capture(t: float) -> None:
        if not due or t + 1e-9 < due[0]:
            return
        due.pop(0)
        data.qpos[:] = runner.sim.qpos.numpy()[0]
        data.qvel[:] = runner.sim.qvel.numpy()[0]
        mujoco.mj_forward(model, data)
        res = runner.zmp()
        p_csp = res.p_csp[0].numpy().astype(np.float64)
        markers = Markers(p_csp=p_csp)
        if bool(res.valid[0]):
            force, torque = runner.ground_wrench(0)
            ground = torch.as_tensor([float(res.zmp_ground[0, 2]) if res.zmp_ground is not None
                                      else float(p_csp[2])], dtype=force.dtype)
            low = zmp_lib.zmp_from_wrench(ground, force, torque)[0].numpy()
            high = zmp_lib.zmp_from_wrench(ground + ZML_HEIGHT, force, torque)[0].numpy()
            markers = Markers(p_csp=p_csp, zmp=res.zmp[0].numpy().astype(np.float64),
                              zml=(low.astype(np.float64), high.astype(np.float64)))
        follow(cam, data.xpos[pelvis], SIDE_VIEW)
        frames.append(render_frame(renderer, data, cam, markers))

    runner.run(max(times) + 0.05, 0.3, push=push, on_step=capture)
    renderer.close()
    _save_strip(frames, [f"t = {t:.1f} s" for t in sorted(times)[:len(frames)]], path)
    return Path(path)


def _save_strip(frames: list[np.ndarray], labels: list[str], path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(len(frames), 1)
    fig, axes = plt.subplots(1, n, figsize=(2.4 * n, 3.2), squeeze=False)
    for ax, frame, label in zip(axes[0], frames, labels, strict=False):
        ax.imshow(frame)
        ax.set_title(label, fontsize=9)
        ax.axis("off")
    save_figure(fig, path)
