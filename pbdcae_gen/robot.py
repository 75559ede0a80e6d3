"""The robot's schema: what the 13 motor values of every demonstration, LSTM and
policy step are, in order.  Nothing else in the package spells out 12 or 13.

Joint angles in degrees, right arm then left arm, each arm in the order of
ARM_JOINTS (synth/kinematics.py gives their axes for the demonstrator); then
the gripper command, 0 open .. 1 closed (the paper records the right gripper
only).
"""
from __future__ import annotations

ARM_JOINTS = ("shoulder_yaw", "shoulder_pitch", "elbow_pitch", "wrist_roll", "wrist_pitch", "hand_roll")
JOINT_NAMES = tuple(f"r_{j}" for j in ARM_JOINTS) + tuple(f"l_{j}" for j in ARM_JOINTS)
GRIPPER_NAME = "r_gripper"
GRIPPER_HAND_ROLL = "r_hand_roll"   # the gripper hand's roll: the towel's yaw sets it at the grasp

NUM_JOINTS = len(JOINT_NAMES)        # 12
NUM_GRIPPERS = 1
MOTOR_DIMS = NUM_JOINTS + NUM_GRIPPERS   # 13: the motor part of an LSTM input x_t = [features, joints, gripper]


def joint_slice(n_features: int) -> slice:
    """Where the joint angles sit in x_t = [features (n_features), joints, gripper]."""
    return slice(n_features, n_features + NUM_JOINTS)


def gripper_index(n_features: int) -> int:
    """Where the gripper command sits in x_t."""
    return n_features + NUM_JOINTS
