"""The MuJoCo scene as MJCF text, built from the fold-line world's SceneParams.

Geometry is the demonstrator's (synth/kinematics.py, synth/render.py): world frame on the
table top at the robot's edge, x forward, y left, z up; the two arms' shoulders, link lengths
and joint axes are kinematics.forward's, so the same joint angles put the same fingertip at the
same place in both worlds and synth.kinematics.inverse is this robot's IK too.  The head camera
is the demonstrator's (pose, 62 deg field of view, the scene's jitter).

What MuJoCo adds: position servos on the 12 joints and on the right gripper's two fingers
(gravity-compensated links), a table with friction, and the towel as a flex cloth (a grid of
vertex bodies held by edge constraints) that collides with the table, the fingers and the arm
links, and (optionally) with itself.

Collision bits: table 1/1, cloth 2/1, robot 4/2: the cloth touches the table and the robot,
the robot touches neither the table nor itself (its servos are the controller's business).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...robot import ARM_JOINTS
from ...synth.kinematics import LINK_FORE, LINK_HAND, LINK_UPPER, SHOULDER
from ...synth.render import TABLE_X, TABLE_Y
from ...synth.scene import SceneParams

FINGER_TRAVEL = 0.018       # m each finger moves from closed to open (0.043 m gap open, 0.007 closed)
FINGER_CLOSED_GAP = 0.007   # m between the finger pads at gripper command 1
FINGER_LENGTH = 0.045       # m, the pads end at the tip
TOWEL_Z = 0.003             # m: the cloth's vertices start this high (their radius 2 mm + 1 mm)


@dataclass(frozen=True)
class ClothSpec:
    """The cloth and the integration: what changes cost and fidelity, never the scene's look.
    grid: vertices per side (the towel's rectangle is grid x grid); timestep in s."""
    grid: int = 10
    timestep: float = 0.004
    selfcollide: bool = False
    mass: float = 0.06            # kg, the whole towel (a 25 cm cotton towel weighs 40-80 g)
    friction: float = 0.9         # cloth-table and cloth-finger
    edge_solref: str = "0.02 1"   # edge constraints: time constant and damping ratio


def _rgba(rgb, gain=(1.0, 1.0, 1.0)) -> str:
    c = np.clip(np.asarray(rgb, np.float64) * np.asarray(gain) / 255.0, 0.0, 1.0)
    return f"{c[0]:.4f} {c[1]:.4f} {c[2]:.4f} 1"


def head_camera(params: SceneParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, camera x (right) and y (up) axes of the demonstrator's head camera."""
    jx, jy, jz = params.camera_jitter
    pos = np.array([-0.10 + jx, jy, 0.72 + jz])
    fwd = np.array([0.36, 0.0, 0.0]) - pos
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return pos, right, np.cross(right, fwd)


def _arm(side: str, rgba: str) -> str:
    """One arm: the bodies and joints of kinematics.forward (yaw z, pitch y, elbow y, wrist
    roll x, wrist pitch y, hand roll x); the right hand carries the fingers and the pinch site."""
    j = [f"{side}_{name}" for name in ARM_JOINTS]
    s = SHOULDER[side]
    hand = _fingers() if side == "r" else (
        f'<geom type="box" pos="{LINK_HAND - 0.02:.3f} 0 0" size="0.02 0.012 0.006" rgba="0.16 0.16 0.18 1"/>')
    return f"""
    <body name="{side}_upper" childclass="robot" pos="{s[0]} {s[1]} {s[2]}" gravcomp="1">
      <joint name="{j[0]}" axis="0 0 1"/><joint name="{j[1]}" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 {LINK_UPPER} 0 0" size="0.027" rgba="{rgba}" mass="1.2"/>
      <body name="{side}_fore" pos="{LINK_UPPER} 0 0" gravcomp="1">
        <joint name="{j[2]}" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 {LINK_FORE} 0 0" size="0.022" rgba="{rgba}" mass="0.8"/>
        <body name="{side}_hand" pos="{LINK_FORE} 0 0" gravcomp="1">
          <joint name="{j[3]}" axis="1 0 0"/><joint name="{j[4]}" axis="0 1 0"/><joint name="{j[5]}" axis="1 0 0"/>
          <geom type="capsule" fromto="0 0 0 {LINK_HAND - FINGER_LENGTH:.3f} 0 0" size="0.017" rgba="{rgba}" mass="0.3"/>
          {hand}
        </body>
      </body>
    </body>"""


def _fingers() -> str:
    """Two pads that slide along the hand's y (the fingers' spread, kinematics 'spread') and
    the pinch site between their tips: kinematics.forward's 'tip'."""
    x0, half = LINK_HAND - FINGER_LENGTH / 2, FINGER_LENGTH / 2
    base = FINGER_CLOSED_GAP / 2 + 0.003
    pads = "".join(f"""
          <body name="r_finger_{k}" pos="0 {sgn * base:.4f} 0" gravcomp="1">
            <joint name="r_finger_{k}" type="slide" axis="0 {sgn} 0" range="0 {FINGER_TRAVEL}"/>
            <geom type="box" pos="{x0:.4f} 0 0" size="{half:.4f} 0.003 0.009" rgba="0.16 0.16 0.18 1" mass="0.03"/>
          </body>""" for k, sgn in (("a", 1), ("b", -1)))
    return (f'<geom type="box" pos="{LINK_HAND - FINGER_LENGTH - 0.006:.3f} 0 0" size="0.006 0.03 0.012" '
            f'rgba="0.16 0.16 0.18 1" mass="0.05"/>{pads}\n'
            f'          <site name="pinch" pos="{LINK_HAND} 0 0" size="0.003" rgba="0 0 0 0"/>')


def _towel(params: SceneParams, spec: ClothSpec) -> str:
    n = spec.grid
    sx, sy = params.towel_size
    cx, cy = params.towel_center
    sc = "auto" if spec.selfcollide else "none"
    return f"""
    <flexcomp name="towel" type="grid" dim="2" count="{n} {n} 1" spacing="{sx / (n - 1):.5f} {sy / (n - 1):.5f} 0.01"
              pos="{cx:.5f} {cy:.5f} {TOWEL_Z}" euler="0 0 {params.towel_yaw:.6f}" radius="0.002"
              mass="{spec.mass}" rgba="{_rgba(params.towel_front, params.gain)}">
      <contact condim="3" friction="{spec.friction}" selfcollide="{sc}" solref="0.004 1"
               contype="2" conaffinity="1"/>
      <edge equality="true" solref="{spec.edge_solref}"/>
    </flexcomp>"""


def _actuators() -> str:
    servo = "".join(f'<position name="{s}_{j}" joint="{s}_{j}" kp="400" kv="25" ctrlrange="-6.3 6.3"/>'
                    for s in ("r", "l") for j in ARM_JOINTS)
    fingers = "".join(f'<position name="r_finger_{k}" joint="r_finger_{k}" kp="60" kv="2" '
                      f'ctrlrange="0 {FINGER_TRAVEL}"/>' for k in ("a", "b"))
    return f"<actuator>{servo}{fingers}</actuator>"


def scene_xml(params: SceneParams, spec: ClothSpec, height: int, width: int) -> str:
    """The whole model: robot, table, floor, light, head camera and towel of one scene."""
    pos, right, up = head_camera(params)
    light = -np.asarray(params.light_dir, np.float64)
    tx = (TABLE_X[0] + TABLE_X[1]) / 2, (TABLE_X[1] - TABLE_X[0]) / 2
    ty = (TABLE_Y[0] + TABLE_Y[1]) / 2, (TABLE_Y[1] - TABLE_Y[0]) / 2
    arm = _rgba(params.arm_rgb, params.gain)
    return f"""<mujoco model="pbdcae-cloth">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{spec.timestep}" integrator="implicitfast" solver="Newton" iterations="30" tolerance="1e-6"/>
  <size memory="64M"/>
  <visual><quality shadowsize="0" offsamples="0"/><global offwidth="{width}" offheight="{height}"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.25 0.25 0.25" specular="0 0 0"/></visual>
  <default>
    <default class="robot">
      <joint damping="2" armature="0.02"/>
      <geom contype="4" conaffinity="2" friction="{spec.friction} 0.005 0.0001" solref="0.004 1"/>
    </default>
  </default>
  <worldbody>
    <light directional="true" pos="{params.light_xy[0]:.3f} {params.light_xy[1]:.3f} 2" dir="{light[0]:.4f} {light[1]:.4f} {light[2]:.4f}"
           diffuse="0.55 0.55 0.55" specular="0 0 0" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="4 4 0.1" rgba="{_rgba(params.floor_rgb, params.gain)}"
          contype="0" conaffinity="0"/>
    <geom name="table" type="box" pos="{tx[0]:.4f} {ty[0]:.4f} -0.02" size="{tx[1]:.4f} {ty[1]:.4f} 0.02"
          rgba="{_rgba(params.table_rgb, params.gain)}" contype="1" conaffinity="1"/>
    <camera name="head" pos="{pos[0]:.5f} {pos[1]:.5f} {pos[2]:.5f}" fovy="62"
            xyaxes="{right[0]:.6f} {right[1]:.6f} {right[2]:.6f} {up[0]:.6f} {up[1]:.6f} {up[2]:.6f}"/>
    {_arm("r", arm)}
    {_arm("l", arm)}
    {_towel(params, spec)}
  </worldbody>
  <equality>
    <connect name="grasp" body1="r_hand" body2="towel_0" anchor="0 0 0" active="false" solref="0.01 1"/>
  </equality>
  {_actuators()}
</mujoco>"""
