"""DAgger for the motion generator (issue 16): roll the policy out, label the states it visits
with the scripted operator (synth/expert.py), retrain on the demonstrations plus every visit.

    pbdcae-gen train dagger --policy RUN0 --data demos.h5 -o DIR --rounds 3 --episodes 40

Round r (1..rounds) rolls the policy of round r-1 (round 0: --policy) out on `episodes` new
scenes (seeds (seed, r, i, 0xDA66), apart from `data synth`'s and from `rollout`'s), records per
step the LSTM input it saw (features, joint and gripper readings) and the expert's command from
that state, and trains the policy of round r on the demonstration file and the visits of
rounds 1..r (train lstm --dagger DIR --init-from the previous round: the same encoder and
normalization, its weights as the start): per optimizer step the paper's loss on a batch of
demonstrations plus --dagger-weight times the motor loss (losses.motor_loss: the expert's
joints and gripper as targets, the gripper weighted --gripper-weight) on a batch of visits.
The executed command is the policy's, or the expert's with probability --expert-mix per step
(DAgger's beta; 0 by default, pure on-policy).  The expert is the operator that recorded the
demonstration file, its `hand_start` included (operator_hand_start).

The folder:
    DIR/dagger.json                 settings, and per finished round its rollout success
    DIR/round_RR/visits.npz         x_EEEE (T, D) visited inputs, y_EEEE (T, 13) expert commands,
                                    info (JSON: seeds, successes, the policy rolled out,
                                    expert_hand_start)
    DIR/round_RR/lstm/              the `train lstm` run of round RR (the last one is the result)
--resume continues where it stopped: a round whose visits exist is not rolled out again, and a
round's unfinished training resumes from its checkpoint.  Every file is written atomically.
"""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass

import numpy as np
from tqdm import tqdm

from ..common.atomic import atomic_path, read_json, resumable_folder, write_json_atomic
from ..common.errors import NothingToDo, PbdcaeError
from ..data.demofile import open_demos
from ..lstm.checkpoint import load_lstm
from ..runtime.gripper import RULES, make_rule
from ..runtime.policy import Policy
from ..runtime.rollout import drive
from ..synth.expert import ScriptedExpert
from ..synth.scene import Demonstrator
from ..synth.script import HAND_STARTS
from .train import LstmSettings, train_lstm
from .visits import VISITS, round_dir

DAGGER_FORMAT = "pbdcae-dagger"
SEED_TAG = 0xDA66


def dagger_seed(seed: int, round_: int, i: int) -> int:
    return int(np.random.SeedSequence([seed, round_, i, SEED_TAG]).generate_state(1)[0])


def operator_hand_start(data: str) -> str:
    """The hand start of the operator that recorded `data` (its episodes' `hand_start`, "grasp"
    where absent: every file before the option, and imported recordings).  Why: the expert labels
    as that operator, so visits and demonstrations teach one motion, not two first approaches."""
    with open_demos(data) as d:
        starts = {str(d.attrs(n).get("hand_start", "grasp")) for n in d.names()}
        worlds = {str(d.attrs(n).get("world", "fold-line")) for n in d.names()}
    if worlds != {"fold-line"}:
        raise PbdcaeError(f"{data}: episodes of world(s) {', '.join(sorted(worlds))}: the expert is the fold-line "
                          "world's operator and relabels fold-line scenes; expected fold-line recordings")
    if len(starts) != 1 or not starts <= set(HAND_STARTS):
        raise PbdcaeError(f"{data}: episodes' hand_start {sorted(starts)}: expected one of "
                          f"{', '.join(HAND_STARTS)}, the same in every episode (the expert is one operator)")
    return starts.pop()


def collect(policy, seeds: list[int], steps: int, expert_mix: float = 0.0, mix_seed: int = 0,
            progress: bool = True, hand_start: str = "grasp") -> tuple[dict, list[dict]]:
    """Roll `policy` out on the scenes of `seeds`; (arrays for visits.npz, per-episode results)."""
    arrays, results = {}, []
    rng = np.random.default_rng([mix_seed, SEED_TAG])
    for i, seed in enumerate(tqdm(seeds, desc="dagger rollout", unit="ep", disable=not progress)):
        demo = Demonstrator(policy.height, policy.width, seed)
        expert = ScriptedExpert(seed, hand_start=hand_start)
        xs, ys = [], []

        def labelled(demo, cmd, grip, expert=expert, xs=xs, ys=ys):
            """The expert's command from the state the policy saw; executed with probability expert_mix."""
            label, label_grip = expert.label(demo.joints, demo.gripper, demo.towel)
            xs.append(policy.last_input.copy())
            ys.append(np.concatenate([label, np.float32([label_grip])]))
            if expert_mix > 0 and rng.random() < expert_mix:
                return label, label_grip
            return cmd, grip
        for _ in drive(policy, demo, steps, labelled):
            pass
        arrays[f"x_{i:04d}"] = np.asarray(xs, np.float32)
        arrays[f"y_{i:04d}"] = np.asarray(ys, np.float32)
        s = demo.towel.state()
        results.append({"episode": i, "seed": int(seed), "success": bool(s["success"]),
                        "grasped_corner": s["corner"] >= 0})
    return arrays, results


@dataclass(kw_only=True)
class DaggerSettings:
    policy: str                  # the round-0 `train lstm` run
    data: str                    # its demonstration file (aggregated in every round)
    output: str
    rounds: int = 3
    episodes: int = 40           # rollouts per round
    steps: int = 480
    epochs: int = 20             # training epochs per round (over the demonstration batches)
    batch_size: int = 16
    lr: float = 5e-4
    lr_min: float = 1e-5
    dagger_weight: float = 1.0
    gripper_weight: float = 12.0     # the gripper's weight in the visits' motor loss (losses.motor_loss)
    expert_mix: float = 0.0
    backend: str = "cpu"
    gripper_rule: str = "raw"
    seed: int = 0
    threads: int = 0
    resume: bool = False
    force: bool = False
    progress: bool = True


RESUME_MUST_MATCH = ("policy", "data", "episodes", "steps", "epochs", "batch_size", "lr", "lr_min", "dagger_weight",
                     "gripper_weight",
                     "expert_mix", "backend", "gripper_rule", "seed")


def _make_policy(run: str, s: DaggerSettings):
    pol = Policy.from_run(run, backend=s.backend)
    pol.gripper_rule = make_rule(s.gripper_rule)
    return pol


def run_dagger(s: DaggerSettings) -> dict:
    with resumable_folder(s.output, "dagger.json"):     # a failed start leaves no folder
        return _run_dagger(s)


def _run_dagger(s: DaggerSettings) -> dict:
    for name, least in (("rounds", 1), ("episodes", 1), ("steps", 2), ("epochs", 1)):
        if getattr(s, name) < least:
            raise PbdcaeError(f"{name} {getattr(s, name)}: expected >= {least}")
    if not 0.0 <= s.expert_mix <= 1.0:
        raise PbdcaeError(f"expert_mix {s.expert_mix}: expected a probability in [0, 1]")
    if s.gripper_rule not in RULES:
        raise PbdcaeError(f"gripper_rule {s.gripper_rule!r}: expected one of {', '.join(RULES)}")
    s.policy, s.data = os.path.abspath(s.policy), os.path.abspath(s.data)
    state_path = os.path.join(s.output, "dagger.json")
    settings = {k: v for k, v in asdict(s).items() if k not in ("output", "resume", "force", "progress", "rounds",
                                                                 "threads")}
    # The start policy and the data are checked before anything is written: a wrong kind of run
    # (a DCAE run, say) left a dagger.json behind.
    _make_policy(s.policy, s)
    if _motion_recipe_of(s.policy).get("relative_joints"):
        # the visits are recorded in joint angles; their relabelling in the plan's frame is not built
        raise PbdcaeError(f"{s.policy}: trained with `relative_joints`; DAgger rounds take LSTMs whose joints "
                          f"are angles (train the LSTM with `relative_joints` off)")
    hand_start = operator_hand_start(s.data)
    if os.path.exists(state_path):
        state = _read_state(state_path)
        if not s.resume and not s.force:
            raise PbdcaeError(f"{state_path}: already exists (use `resume` to continue or `force` to restart)")
        if s.resume:
            old = state.get("settings", {})
            diff = [k for k in RESUME_MUST_MATCH if old.get(k) != settings.get(k)]
            if diff:
                raise PbdcaeError(f"{diff[0]} {settings.get(diff[0])!r}: {state_path} records {old.get(diff[0])!r}; "
                                  f"`resume` must use the same settings (these differ: {', '.join(diff)})")
        else:
            shutil.rmtree(s.output)
            state = None
    else:
        if s.resume:
            raise PbdcaeError(f"{state_path}: nothing to resume")
        if os.path.isdir(s.output) and os.listdir(s.output):
            raise PbdcaeError(f"{s.output}: exists and is not a DAgger folder (no dagger.json); "
                              f"name a new or empty folder")
        if os.path.exists(s.output) and not os.path.isdir(s.output):
            raise PbdcaeError(f"{s.output}: exists and is not a folder")
        state = None
    if state is None:
        state = {"format": DAGGER_FORMAT, "version": 1, "settings": settings, "expert_hand_start": hand_start,
                 "rounds": []}
        os.makedirs(s.output, exist_ok=True)
        write_json_atomic(state_path, state)
    previous = s.policy
    for r in range(1, s.rounds + 1):
        rd = round_dir(s.output, r)
        lstm_dir = os.path.join(rd, "lstm")
        visits = os.path.join(rd, VISITS)
        done = [x for x in state["rounds"] if x["round"] == r]
        if not os.path.isfile(visits):
            pol = _make_policy(previous, s)
            seeds = [dagger_seed(s.seed, r, i) for i in range(s.episodes)]
            arrays, results = collect(pol, seeds, s.steps, s.expert_mix, mix_seed=s.seed * 1000 + r,
                                      progress=s.progress, hand_start=hand_start)
            info = {"round": r, "policy": previous, "seeds": seeds, "steps": s.steps, "expert_hand_start": hand_start,
                    "successes": sum(x["success"] for x in results), "results": results}
            arrays["info"] = np.array(json.dumps(info))
            os.makedirs(rd, exist_ok=True)
            with atomic_path(visits, prefix=".visits-", suffix=".npz") as tmp:
                np.savez(tmp, **arrays)
            done = []
        if not done:
            with np.load(visits, allow_pickle=False) as z:
                info = json.loads(str(z["info"]))
            state["rounds"] = [x for x in state["rounds"] if x["round"] != r] + [
                {"round": r, "rolled_out": info["policy"], "episodes": len(info["seeds"]),
                 "successes": info["successes"], "success_rate": info["successes"] / len(info["seeds"]),
                 "trained": False}]
            write_json_atomic(state_path, state)
        entry = [x for x in state["rounds"] if x["round"] == r][0]
        if not entry["trained"]:
            ls = LstmSettings(encoder=_encoder_of(previous), data=s.data, output=lstm_dir, epochs=s.epochs,
                              batch_size=s.batch_size, lr=s.lr, lr_schedule="cosine", lr_min=s.lr_min,
                              seed=s.seed + r, threads=s.threads, progress=s.progress,
                              dagger=s.output, dagger_rounds=r, dagger_weight=s.dagger_weight,
                              dagger_gripper_weight=s.gripper_weight,
                              init_from=previous,
                              resume=os.path.isfile(os.path.join(lstm_dir, "lstm.pt")),
                              **_motion_recipe_of(previous))
            try:
                train_lstm(ls)
            except NothingToDo:             # finished before a kill kept it from being recorded
                pass
            entry["trained"] = True
            write_json_atomic(state_path, state)
        previous = lstm_dir
    state["result"] = previous
    write_json_atomic(state_path, state)
    return state


# The previous round's motion-model options carry over: its weights expect its head and
# normalization, its features their projection, and dropping its event weighting would train a
# different recipe than was asked.
INHERITED = ("head", "feature_norm", "event_weight", "event_window", "joint_norm", "feature_weight", "gripper_weight",
             "gripper_lead", "binary_gripper", "feature_head", "plan_head", "plan_ridge", "feature_hold",
             "plan_teacher", "plan_space", "relative_joints", "teacher_misses", "plan_data")


def _read_state(path: str) -> dict:
    state = read_json(path, "expected a DAgger state file")
    if not (isinstance(state, dict) and state.get("format") == DAGGER_FORMAT and isinstance(state.get("rounds"), list)
            and all(isinstance(x, dict) for x in state["rounds"])):
        raise PbdcaeError(f"{path}: not a DAgger state (expected a JSON object with format {DAGGER_FORMAT!r} "
                          f"and a list 'rounds')")
    return state


def _motion_recipe_of(run: str) -> dict:
    """The INHERITED settings of `run` from its run.json ({} for a run without one: the defaults)."""
    path = os.path.join(run, "run.json")
    if not os.path.isfile(path):
        return {}
    recorded = read_json(path, "expected the run's settings")
    if not isinstance(recorded, dict):
        raise PbdcaeError(f"{path}: expected a JSON object of run settings")
    return {k: recorded[k] for k in INHERITED if k in recorded}


def _encoder_of(run: str) -> str:
    _, _, payload = load_lstm(run)
    return payload["encoder"]["run"]
