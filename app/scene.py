"""The field as it is drawn, and the avatar's kinematics: one description for every view.

The participant's page (static/client/) draws its scene from `scene_description`, and its
integrator follows the same `Kinematics` the server integrates with (app/flow/avatar.py,
model/field.py): the page moves the participant's own view every display frame and the
server logs the same pose. The experimenter's live view and the replay (app/live/view.py,
viser) build their scene from the same constants. Nothing here draws.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict

from app.settings import EYE_HEIGHT, HORIZONTAL_FOV_DEG
from model.params import FieldConfig

RGB = tuple[int, int, int]
Vec3 = tuple[float, float, float]

RED: RGB = (220, 30, 30)
POLE: RGB = (95, 135, 205)
OBJECT_COLOR: RGB = (240, 190, 40)
ROBOT_BODY: RGB = (225, 225, 230)
ROBOT_HEAD: RGB = (200, 200, 210)
BLACK: RGB = (15, 15, 15)
GROUND: RGB = (170, 178, 160)
WALL: RGB = (215, 205, 185)
SKY_TOP: RGB = (120, 170, 230)
SKY_HORIZON: RGB = (228, 236, 246)
GRID: RGB = (120, 126, 112)

POLE_RADIUS = 0.12
POLE_HEIGHT = 2.2
WALL_HEIGHT = 1.5
WALL_THICKNESS = 0.15

# The robot (paper §3.1: a rectangular body, a cylindrical head, black marking its front).
# It is about as tall as the participant's eye (EYE_HEIGHT) so that its head and front
# stay in view at the closest a participant can stand (FieldConfig.stop_robot), and it
# holds the object up on a raised arm, above its head: no side of the robot hides it.
BODY: Vec3 = (0.45, 0.5, 1.35)  # depth (along its front), width, height, m
HEAD_RADIUS, HEAD_HEIGHT = 0.2, 0.3
HEAD_Z = BODY[2] + HEAD_HEIGHT / 2  # centre
OBJECT_SIZE = 0.25
OBJECT_Z = HEAD_Z + HEAD_HEIGHT / 2 + 0.15 + OBJECT_SIZE / 2  # centre, clear above the head

# Longest sub-step of the avatar integration: turning and walking are applied in turn,
# so shorter sub-steps follow a curved walk more closely. The page integrates with it too.
MAX_SUBSTEP = 0.025
#: Mouse-look turns the face this far each side of the body.
FACE_LIMIT = math.pi / 2
#: Frames further apart than this (s) are a stall: at a tick inside one the participant saw
#: the frame before it, frozen, and the page reports that frame (`drawn_age` above it).
FRAME_STALL = 0.1


def object_position(offset: float) -> Vec3:
    """Where the held object is drawn in the robot's frame: `offset` ahead (the reach point), raised."""
    return (offset, 0.0, OBJECT_Z)


def robot_parts(offset: float) -> list[tuple[str, RGB, Vec3, Vec3]]:
    """The robot's boxes: name, colour, dimensions, centre in the robot's frame (+x its front)."""
    bx, by, bz = BODY
    # The arm rises beside the robot's left shoulder (not in front of its face) and holds
    # the object from above at the reach point `offset` ahead.
    arm_y = by / 2 + 0.04
    arm_bottom = 0.8 * bz
    arm_top = OBJECT_Z + OBJECT_SIZE / 2 + 0.03  # the object hangs below the hand
    return [
        ("body", ROBOT_BODY, BODY, (0.0, 0.0, bz / 2)),
        # Black on the head and on the chest: the front reads also when the head is out of view.
        ("front", BLACK, (0.1, 0.26, 0.16), (HEAD_RADIUS - 0.03, 0.0, HEAD_Z)),
        ("chest", BLACK, (0.04, 0.3, 0.22), (bx / 2 + 0.01, 0.0, 0.72 * bz)),
        ("shoulder", ROBOT_BODY, (offset, 0.06, 0.06), (offset / 2, arm_y, arm_bottom)),
        ("arm", ROBOT_BODY, (0.06, 0.06, arm_top - arm_bottom), (offset, arm_y, (arm_top + arm_bottom) / 2)),
        ("hand", ROBOT_BODY, (0.05, arm_y, 0.05), (offset, arm_y / 2, arm_top)),
    ]


def walls(field: FieldConfig) -> list[tuple[str, Vec3, Vec3]]:
    """The four walls: name, centre, dimensions (outside the walkable field)."""
    w, h, t = field.width, field.height, WALL_THICKNESS
    return [
        ("n", (0.0, h / 2 + t / 2, WALL_HEIGHT / 2), (w + 2 * t, t, WALL_HEIGHT)),
        ("s", (0.0, -h / 2 - t / 2, WALL_HEIGHT / 2), (w + 2 * t, t, WALL_HEIGHT)),
        ("e", (w / 2 + t / 2, 0.0, WALL_HEIGHT / 2), (t, h, WALL_HEIGHT)),
        ("w", (-w / 2 - t / 2, 0.0, WALL_HEIGHT / 2), (t, h, WALL_HEIGHT)),
    ]


class _Out(BaseModel):
    model_config = ConfigDict(frozen=True)


class Kinematics(_Out):
    """How the avatar moves: what the server integrates and the page predicts with."""

    walk_speed: float
    back_speed: float
    turn_speed: float
    max_substep: float
    width: float
    height: float
    wall_margin: float
    stop_pole: float
    stop_robot: float
    poles: list[tuple[float, float]]
    face_limit: float
    eye_height: float
    horizontal_fov_deg: float
    frame_stall: float


class Box(_Out):
    name: str
    color: RGB
    size: Vec3
    center: Vec3


class SceneDescription(_Out):
    """Everything the page needs to draw the field (z up, metres, colours as 0-255 RGB)."""

    kinematics: Kinematics
    width: float
    height: float
    ground: RGB
    grid: RGB
    sky_top: RGB
    sky_horizon: RGB
    walls: list[Box]
    wall_color: RGB
    poles: dict[str, tuple[float, float]]
    pole_radius: float
    pole_height: float
    pole_color: RGB
    target_color: RGB
    robot_parts: list[Box]
    robot_head: Box
    object: Box
    home: tuple[float, float]
    start: tuple[float, float, float]


def kinematics(field: FieldConfig) -> Kinematics:
    return Kinematics(
        walk_speed=field.walk_speed, back_speed=field.back_speed, turn_speed=field.turn_speed,
        max_substep=MAX_SUBSTEP, width=field.width, height=field.height, wall_margin=field.wall_margin,
        stop_pole=field.stop_pole, stop_robot=field.stop_robot,
        poles=[field.poles[k] for k in sorted(field.poles)],
        face_limit=FACE_LIMIT, eye_height=EYE_HEIGHT, horizontal_fov_deg=HORIZONTAL_FOV_DEG, frame_stall=FRAME_STALL,
    )  # fmt: skip


def scene_description(field: FieldConfig) -> SceneDescription:
    off = field.object_offset
    return SceneDescription(
        kinematics=kinematics(field),
        width=field.width, height=field.height,
        ground=GROUND, grid=GRID, sky_top=SKY_TOP, sky_horizon=SKY_HORIZON,
        walls=[Box(name=n, color=WALL, size=d, center=c) for n, c, d in walls(field)], wall_color=WALL,
        poles={str(k): v for k, v in sorted(field.poles.items())},
        pole_radius=POLE_RADIUS, pole_height=POLE_HEIGHT, pole_color=POLE, target_color=RED,
        robot_parts=[Box(name=n, color=c, size=d, center=p) for n, c, d, p in robot_parts(off)],
        robot_head=Box(name="head", color=ROBOT_HEAD, size=(HEAD_RADIUS, HEAD_RADIUS, HEAD_HEIGHT), center=(0.0, 0.0, HEAD_Z)),
        object=Box(name="object", color=OBJECT_COLOR, size=(OBJECT_SIZE,) * 3, center=object_position(off)),
        home=field.home, start=field.start,
    )  # fmt: skip
