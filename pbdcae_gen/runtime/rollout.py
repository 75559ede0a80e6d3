"""Closed loop in a world (worlds/: fold-line or mujoco): `pbdcae-gen rollout` and `pbdcae-gen run`.

rollout: for each episode a new scene (seeds (seed, i, 0x0110), never used by
`data synth`), the robot at its home pose; every step the policy sees the
rendered frame and the current joints and gripper, and its output is the next
command the world executes.  Success is the world's own test at the end of the
episode (world.outcome(): the fold-line towel's criterion, synth/towel.py, or the
cloth's, worlds/mujoco/success.py).

run: replays a recorded episode through the policy, one step at a time, with
the recorded frames and joints as input (open loop), and reports the
single-step joint error of the policy's predictions.
"""
from __future__ import annotations

import os

import numpy as np
from PIL import Image
from tqdm import tqdm

from ..data.demofile import DemoFile, DemoWriter
from ..common.errors import PbdcaeError
from ..common.atomic import write_json_atomic
from ..robot import NUM_JOINTS
from ..synth.script import RATE_HZ
from ..worlds import DEFAULT_WORLD, check_world, make_world


def rollout_seed(seed: int, i: int) -> int:
    return int(np.random.SeedSequence([seed, i, 0x0110]).generate_state(1)[0])


def rollout(policy, episodes: int, seed: int, steps: int, height: int = 142, width: int = 142,
            output: str | None = None, progress: bool = True, sheets: int = 2, record: str | None = None,
            force: bool = False, world: str = DEFAULT_WORLD) -> dict:
    """record: also write every rollout as an episode of a demonstration file (frames, the joints
    and gripper the robot was at for each frame), e.g. for `data export lerobot`."""
    check_world(world)
    if episodes < 1:
        raise PbdcaeError(f"episodes {episodes}: expected >= 1")
    if steps < 2:
        raise PbdcaeError(f"steps {steps}: expected >= 2")
    writer = DemoWriter(record, height, width, force=force) if record else None
    try:
        summary = _rollout(policy, episodes, seed, steps, (height, width), output, (progress, sheets), writer, world)
    except BaseException:
        if writer is not None:
            writer.close(ok=False)
        raise
    if writer is not None:
        writer.close(ok=True)
    return summary


def drive(policy, demo, steps: int, executed=None):
    """The closed loop, written once for `rollout` and DAgger's collection (motion/dagger.py):
    the scene is reset, then every step the policy sees the rendered frame and the robot's joints
    and gripper, and its command -- or what executed(demo, joints, gripper) returns instead, called
    before the scene moves -- is the next one the demonstrator executes (the gripper clipped to
    [0, 1]).  Yields each frame, the first one included, with `demo` at the state it shows."""
    frame = demo.reset()
    if hasattr(policy, "bind_scene"):
        policy.bind_scene(demo)
    policy.reset()
    yield frame
    for _ in range(steps):
        joints, grip = policy.step(frame, demo.joints, demo.gripper)
        if executed is not None:
            joints, grip = executed(demo, joints, grip)
        frame = demo.step(joints, float(np.clip(grip, 0.0, 1.0)))
        yield frame


def _rollout(policy, episodes, seed, steps, size, output, show, writer, world_name) -> dict:
    progress, sheets = show
    results, criterion = [], ""
    for i in tqdm(range(episodes), desc="rollout", unit="ep", disable=not progress):
        world = make_world(world_name, *size, rollout_seed(seed, i))
        kept, states = [], []
        try:
            for frame in drive(policy, world, steps):
                kept.append(frame)
                states.append((np.array(world.joints, np.float32), float(world.gripper)))
            results.append({"episode": i, "seed": world.seed, **world.outcome()})
            criterion = world.criterion
        finally:
            world.close()
        if writer is not None:     # step t: the frame the policy saw and where the robot was then
            writer.add_episode(f"rollout{i:04d}", np.stack(kept), np.stack([j for j, _ in states]),
                               np.array([[g] for _, g in states], np.float32), rate_hz=RATE_HZ,
                               source=f"rollout:{policy.backend}:{world_name}", robot=world.robot,
                               split="train", seed=world.seed, fold_success=results[-1]["success"])
        if output and i < sheets:
            _sheet(np.stack(kept), os.path.join(output, f"rollout_{i:02d}.png"), results[-1])
    rate = sum(r["success"] for r in results) / len(results)
    view = policy.settings() if hasattr(policy, "settings") else {}
    summary = {"world": world_name, **view, "episodes": episodes, "steps": steps, "seed": seed, "backend": policy.backend,
               "max_joint_step_deg": float(getattr(policy, "max_joint_step_deg", 0.0)),
               "gripper_rule": getattr(getattr(policy, "gripper_rule", None), "name", "raw"),
               "success_rate": rate, "successes": sum(r["success"] for r in results),
               "criterion": criterion, "results": results}
    if output:
        write_json_atomic(os.path.join(output, "rollouts.json"), summary, sort_keys=False)
    return summary


def _sheet(frames, path, result):
    idx = np.linspace(0, len(frames) - 1, 12).round().astype(int)
    rows = [np.concatenate(list(frames[idx[r * 6:(r + 1) * 6]]), axis=1) for r in range(2)]
    img = Image.fromarray(np.concatenate(rows, axis=0))
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    img.save(path)


def replay(policy, data: str, episode) -> dict:
    """Open-loop replay of one recorded episode: single-step joint prediction error (degrees)."""
    with DemoFile(data) as demos:
        ep = demos.episode(int(episode) if str(episode).isdigit() else episode)
        frames = demos.frames(ep.name)
        joints, grip = demos.joints[ep.name], demos.gripper[ep.name]
    policy.reset()
    preds = []
    for t in range(ep.length - 1):
        j, g = policy.step(frames[t], joints[t], float(grip[t, 0]))
        preds.append(np.concatenate([j, [g]]))
    preds = np.array(preds)
    err = preds[:, :NUM_JOINTS] - joints[1:]
    return {"episode": ep.name, "steps": ep.length - 1, "joint_rmse_deg": float(np.sqrt(np.mean(err ** 2))),
            "gripper_rmse": float(np.sqrt(np.mean((preds[:, NUM_JOINTS] - grip[1:, 0]) ** 2))),
            "timing_ms": {k: 1e3 * v / max(policy.timing["steps"], 1) for k, v in policy.timing.items()
                          if k != "steps"}}
