"""Worlds a policy acts in, behind one interface (base.py):

fold-line   synth/scene.Demonstrator: the rendered fold-line towel (fast, numpy only; the default)
mujoco      worlds/mujoco: MuJoCo 4.0 physics, a flex cloth, position-servoed arms (worlds/mujoco/world.py)

make_world(name, height, width, seed) builds one scene; mujoco is imported only when asked for
(a heavy dependency, loaded by the first ClothWorld).
"""
from __future__ import annotations

from ..common.errors import PbdcaeError
from ..synth.scene import Demonstrator
from .base import World
from .mujoco.world import ClothWorld       # imports mujoco itself only when a ClothWorld is built

WORLDS = ("fold-line", "mujoco")
DEFAULT_WORLD = "fold-line"


def check_world(name: str) -> str:
    if name not in WORLDS:
        raise PbdcaeError(f"world {name!r}: expected one of {', '.join(WORLDS)}")
    return name


def make_world(name: str, height: int = 142, width: int = 142, seed: int = 0) -> World:
    if check_world(name) == "fold-line":
        return Demonstrator(height, width, seed)
    return ClothWorld(height, width, seed)


__all__ = ["WORLDS", "DEFAULT_WORLD", "World", "check_world", "make_world"]
