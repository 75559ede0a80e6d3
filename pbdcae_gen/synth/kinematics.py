"""Two 6-DoF arms, modelled on the Nextage Open's layout (not its exact dimensions).

World frame: origin on the table top at the robot's edge, x forward (away from
the robot), y to the robot's left, z up; metres.  Joint angles in degrees,
per arm in this order (the recorded order of robot.JOINT_NAMES: right arm, then left arm):

  shoulder_yaw   about z            (positive turns the arm to the left)
  shoulder_pitch about the arm's y  (positive lowers the upper arm)
  elbow_pitch    about the arm's y  (positive bends the forearm down)
  wrist_roll     about the forearm
  wrist_pitch    about the wrist's y
  hand_roll      about the hand axis (turns the fingers)

The tip is the point between the finger tips, LINK_HAND beyond the wrist.
"""
from __future__ import annotations

import numpy as np

LINK_UPPER = 0.37
LINK_FORE = 0.36
LINK_HAND = 0.10
SHOULDER = {"r": np.array([-0.12, -0.17, 0.26]), "l": np.array([-0.12, 0.17, 0.26])}


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a):                          # positive angle turns x towards -z (down)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def forward(side: str, q_deg) -> dict:
    """Points of one arm: shoulder, elbow, wrist, tip (3,), and the finger spread direction (3,)."""
    q = np.radians(np.asarray(q_deg, dtype=np.float64))
    s = SHOULDER[side]
    r1 = _rz(q[0]) @ _ry(q[1])
    elbow = s + r1[:, 0] * LINK_UPPER
    r2 = r1 @ _ry(q[2])
    wrist = elbow + r2[:, 0] * LINK_FORE
    r4 = r2 @ _rx(q[3]) @ _ry(q[4])
    tip = wrist + r4[:, 0] * LINK_HAND
    r5 = r4 @ _rx(q[5])
    return {"shoulder": s, "elbow": elbow, "wrist": wrist, "tip": tip, "spread": r5[:, 1]}


def inverse(side: str, tip, finger_yaw_deg: float = 0.0) -> np.ndarray:
    """Joint angles (degrees) that put the tip at `tip` with the hand pointing straight
    down and the fingers spread along world yaw `finger_yaw_deg`.  Elbow-up solution;
    an unreachable point gets the arm stretched towards it."""
    s = SHOULDER[side]
    wrist = np.asarray(tip, dtype=np.float64) + np.array([0.0, 0.0, LINK_HAND])
    d = wrist - s
    yaw = np.arctan2(d[1], d[0])
    r, down = np.hypot(d[0], d[1]), -d[2]
    reach = np.hypot(r, down)
    cos_elbow = (reach ** 2 - LINK_UPPER ** 2 - LINK_FORE ** 2) / (2 * LINK_UPPER * LINK_FORE)
    elbow = np.arccos(np.clip(cos_elbow, -1.0, 1.0))
    pitch = np.arctan2(down, r) - np.arctan2(LINK_FORE * np.sin(elbow), LINK_UPPER + LINK_FORE * np.cos(elbow))
    wrist_pitch = np.pi / 2 - pitch - elbow
    hand_roll = yaw + np.pi / 2 - np.radians(finger_yaw_deg)
    hand_roll = (hand_roll + np.pi) % (2 * np.pi) - np.pi
    return np.degrees([yaw, pitch, elbow, 0.0, wrist_pitch, hand_roll])


def both_arms(joints_deg) -> dict:
    """forward() of the right arm (joints 0..5) and the left arm (joints 6..11)."""
    j = np.asarray(joints_deg, dtype=np.float64)
    return {"r": forward("r", j[:6]), "l": forward("l", j[6:12])}
