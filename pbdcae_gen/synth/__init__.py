"""The embedded synthetic cloth-folding demonstrator (numpy + Pillow, no torch).

kinematics.py: the two 6-DoF arms (forward and inverse kinematics)
towel.py:      the towel and its fold-line deformation, grasping, success criterion
render.py:     head camera and rasterization
scene.py:      Demonstrator, the step API (joints + gripper -> frame, towel state)
script.py:     scripted, operator-like demonstrations
"""
from ..robot import GRIPPER_NAME, JOINT_NAMES
from .scene import Demonstrator, SceneParams
from .script import scripted_commands, synthesize_episode

__all__ = ["JOINT_NAMES", "GRIPPER_NAME", "Demonstrator", "SceneParams", "scripted_commands", "synthesize_episode"]
