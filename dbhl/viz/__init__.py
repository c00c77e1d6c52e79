"""Looking at the task: `dbhl play` (passive viewer or an offscreen mp4 with the ZMP overlay).

`dbhl.viz.gl` decides the OpenGL backend and must run before anything imports mujoco (MuJoCo
reads MUJOCO_GL once, when it is first imported); the other modules import mujoco.
"""
