"""Collision classes shared by the robot and the terrain.

MuJoCo collides geoms a, b when (a.contype & b.conaffinity) or (b.contype & a.conaffinity).
Robot geoms are (ROBOT, TERRAIN) and terrain geoms (TERRAIN, ROBOT): robot–terrain pairs collide,
robot–robot pairs do not (no self-collision) and static terrain pairs are never tested.
With self-collision on, robot geoms get (ROBOT, ROBOT | TERRAIN). With leg collision on, the
geoms of each leg (thigh, shank, foot) add their own side's bit to contype and the other side's to
conaffinity: left–right leg pairs collide, pairs within a leg or with the upper body still do not.
"""

ROBOT = 2
TERRAIN = 1
LEFT_LEG = 4
RIGHT_LEG = 8
VISUAL_GROUP = 2  # shown by default in MuJoCo's viewer
COLLISION_GROUP = 3  # hidden by default; toggle with '3' in the viewer
