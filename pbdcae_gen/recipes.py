"""Named recipes: the whole study as one command, `pbdcae-gen recipe run NAME -o DIR`.

    pbdcae-gen recipe show beyond-paper          # the commands it runs, in order
    pbdcae-gen recipe run beyond-paper -o study  # runs them; --resume continues after a stop

'paper' is the reproduction of docs/reproduction.md: the paper's 50 training scenes, its
losses and LSTM, the raw gripper command.  'beyond-paper' is issue 16's improvement, each
change measured there: 400 training scenes instead of 50 (diversity at a fixed frame budget),
the encoder fine-tuned on them, the LSTM trained on them, then DAgger rounds with the
scripted operator as the expert (half of the executed steps the expert's, --expert-mix 0.5).
It is what issue 16 measured, not a recipe that meets its goal: on this CPU budget the PB policy
still misses the grasp, because its 64 features barely hold the towel corner
(docs/reproduction.md, "Issue 16").  'vision' is issue 21's: demonstrations with recoveries
(a missed grasp reopened and retried) that start at the home posture as a rollout does
(--hand-start home), the encoder trained with a motion head beside the
reconstruction (the joints at the next gripper change and 20 steps ahead, from the recording
only), then the whole encoder taught the episode's plan from the first frames of 12,000 short
demonstrations (--aux-target plan --aux-frames 1 --taught-frames-only, the reconstruction of
those frames kept as a regulariser), then its dense layers for the plan alone on the same frames
(--dense-only, every variant: a binary encoder's convolution bits or a float one's values cached),
the LSTM on the plan read out of the first frame (taught with the recorded plans), with
first-step feature normalization and the gripper events weighted, trained with `members` seeds (6 at full scale), of which the `select` (4) that fold
most on 50 validation scenes (rollout seed 100) are merged into one LSTM that predicts their
mean (train ensemble --select; on the oracle 45/50 and 49/50 on two test scene sets, where the
members fold 15-41/50 and all four seeds merged 36/50 and 42/50).  The oracle diagnostic is
trained with the image LSTMs' own recipe, its plan read out of frame 0's towel state: with the
recorded plans as teacher the LSTMs' weights do not depend on the encoder, so the oracle against
PB measures the read-out alone (docs/reproduction.md, Issue 21 section 14).  It ends with the
corner read-back on 2,000 new scenes and the best PB policy as a policy pack (policy/).
All end with the same closed-loop test (50 new scenes) and the paper's open-loop test on the
75-scene set's validation episodes.

A recipe is a list of steps, each one pbdcae-gen command run in this process; DIR/recipe.json
records the finished ones.  --resume skips those and gives the interrupted training step its
own --resume (its checkpoint continues exactly); any other interrupted step is redone with
--force.  The scale 'ci' runs the same steps on the tiny preset with a few short episodes
(the test suite runs it); 'full' is the documented budget.
"""
from __future__ import annotations

import json
import os
import shlex
import shutil
from dataclasses import dataclass

from .common.atomic import resumable_folder, write_json_atomic
from .common.errors import PbdcaeError

RECIPE_FORMAT = "pbdcae-recipe"


@dataclass(frozen=True)
class Step:
    name: str
    argv: str            # pbdcae-gen arguments; {d} is the recipe folder, other {keys} come from the scale
    done_file: str       # relative to the folder: exists once the step has finished
    resumable: bool = False   # a training step: an interrupted one continues with --resume


# budgets: 'full' is what docs/reproduction.md reports, 'ci' a few seconds per step
SCALES = {
    "full": dict(preset="paper", episodes=75, length=440, many=425, many_val=17,
                 dcae_epochs=1, dcae_frames=4000, tune_epochs=2, tune_frames=6000, dcae_batch=16,
                 paper_dcae_epochs=3, paper_dcae_frames=8000,
                 lstm_epochs=100, lstm_batch=8, many_lstm_epochs=40, many_lstm_batch=32,
                 rounds=2, dagger_episodes=50, dagger_epochs=10, roll_episodes=50, steps=480, threads=1,
                 recovery_rate=0.3, aux_weight=0.1, vis_epochs=2, vis_frames=12000, scenes=2000,
                 first=12000, first_val=50, cplan_epochs=3, cplan_batch=16, cplan_lrs=(5e-4, 3e-4), plan_epochs=20,
                 members=6, select=4, mj_episodes=150, mj_dcae_epochs=2, mj_dcae_frames=8000,
                 mj_lstm_epochs=40, mj_lstm_batch=8, workers=2),
    "ci": dict(preset="tiny", episodes=6, length=40, many=9, many_val=3,
               dcae_epochs=1, dcae_frames=64, tune_epochs=1, tune_frames=64, dcae_batch=16,
               paper_dcae_epochs=1, paper_dcae_frames=64,
               lstm_epochs=2, lstm_batch=2, many_lstm_epochs=2, many_lstm_batch=4,
               rounds=1, dagger_episodes=2, dagger_epochs=1, roll_episodes=2, steps=30, threads=1,
               recovery_rate=0.5, aux_weight=0.1, vis_epochs=1, vis_frames=64, scenes=15,
               first=8, first_val=4, cplan_epochs=1, cplan_batch=4, cplan_lrs=(5e-4, 3e-4), plan_epochs=1, members=3,
               select=2, mj_episodes=3, mj_dcae_epochs=1, mj_dcae_frames=64, mj_lstm_epochs=2, mj_lstm_batch=2,
               workers=2),
}

_DCAE = ("train dcae --variant {v} --preset {preset} --batch-size {dcae_batch} --lr-schedule cosine --lr-min 1e-5 "
         "--threads {threads} --quiet")
_LSTM = "train lstm --lr 2e-3 --lr-schedule cosine --lr-min 1e-5 --threads {threads} --quiet"
_ROLL = "rollout --episodes {roll_episodes} --steps {steps} --threads {threads} --quiet"


def _paper(variants, scale: dict) -> list[Step]:
    steps = [_DATA]
    for v in variants:
        steps.append(Step(f"dcae-{v}", _DCAE.format_map(_Keep(v=v)) + " --data {d}/demos.h5 -o {d}/runs/" + v
                          + " --epochs {paper_dcae_epochs} --frames-per-epoch {paper_dcae_frames}",
                          f"runs/{v}/model.pt", resumable=True))
        steps.append(Step(f"lstm-{v}", _LSTM + f" --encoder {{d}}/runs/{v} --data {{d}}/demos.h5 -o {{d}}/runs/{v}-lstm"
                          " --epochs {lstm_epochs} --batch-size {lstm_batch}", f"runs/{v}-lstm/lstm.pt",
                          resumable=True))
    return steps + _tests(variants, "runs/{v}-lstm", "demos.h5", "{lstm_epochs}", "{lstm_batch}")


def _beyond(variants, scale: dict) -> list[Step]:
    steps = [_DATA, Step("data-many", "data synth -o {d}/many.h5 --episodes {many} --val-every {many_val} "
                                      "--length {length} --seed 1 --preset {preset} --quiet", "many.h5")]
    for v in variants:
        steps.append(Step(f"dcae-{v}", _DCAE.format_map(_Keep(v=v)) + " --data {d}/demos.h5 -o {d}/runs/" + v
                          + " --epochs {dcae_epochs} --frames-per-epoch {dcae_frames}", f"runs/{v}/model.pt",
                          resumable=True))
        steps.append(Step(f"dcae-many-{v}", _DCAE.format_map(_Keep(v=v)) + " --data {d}/many.h5 -o {d}/runs/"
                          + v + "-many --init-from {d}/runs/" + v
                          + " --epochs {tune_epochs} --frames-per-epoch {tune_frames}", f"runs/{v}-many/model.pt",
                          resumable=True))
        steps.append(Step(f"lstm-{v}", _LSTM + f" --encoder {{d}}/runs/{v}-many --data {{d}}/many.h5 "
                          f"-o {{d}}/runs/{v}-many-lstm --epochs {{many_lstm_epochs}} --batch-size {{many_lstm_batch}}"
                          " --val-every 5", f"runs/{v}-many-lstm/lstm.pt", resumable=True))
        steps.append(Step(f"dagger-{v}", f"train dagger --policy {{d}}/runs/{v}-many-lstm --data {{d}}/many.h5 "
                          f"-o {{d}}/dagger/{v} --rounds {{rounds}} --episodes {{dagger_episodes}} "
                          f"--epochs {{dagger_epochs}} --batch-size {{many_lstm_batch}} --backend {_backend(v)} "
                          f"--expert-mix 0.5 --threads {{threads}} --quiet", f"dagger/{v}/dagger.json.done",
                          resumable=True))
    return steps + _tests(variants, "dagger/{v}/final", "many.h5", "{many_lstm_epochs}", "{many_lstm_batch}")


# the LSTM of the vision recipe (docs/reproduction.md, "Issue 21": on the oracle with recovery data
# the paper's recipe, --event-weight and --head residual folded 0/50, this 15-38/50 by seed (0-3);
# an ensemble of `members` seeds (train ensemble) 36/50; the 4 of 6 that fold most on validation
# scenes, train ensemble --select 4: 45/50 and 49/50 on two test scene sets, section 8); the image
# policies' LSTMs see the plan read-out of the first frame(s), taught with the recorded plans
# (section 9: --plan-head --feature-hold 10 --plan-teacher 6 and 6/50, merged 6/50; the motion
# head, --feature-head, 2 and 4/50, merged 0/50); the teacher's grasp is a miss until it is
# reopened (section 11: --teacher-misses, seed 0 33/50 against 11/50 without)
VISION_MOTION = "--feature-norm first --event-weight 4"
VISION_INPUT = "--plan-head --feature-hold 1 --plan-teacher --teacher-misses"


def _ensemble(name: str, train: str, folder: str, scale: dict, backend: str) -> list[Step]:
    """scale["members"] LSTM runs of one recipe, seeds 0..members-1 (train: the `train lstm`
    arguments without -o and --seed), of which the scale["select"] that fold most on validation
    scenes (rollout seed 100; the recipe reports seed 0; `backend`: their encoder) are merged into
    `folder` (train ensemble --select: one LSTM, the members' mean)."""
    members = scale["members"]
    steps = [Step(f"{name}-s{k}", train + f" -o {{d}}/{folder}-s{k} --seed {k}", f"{folder}-s{k}/lstm.pt",
                  resumable=True) for k in range(members)]
    steps.append(Step(name, "train ensemble " + " ".join(f"{{d}}/{folder}-s{k}" for k in range(members))
                      + f" -o {{d}}/{folder} --select {{select}} --select-episodes {{roll_episodes}} --select-seed 100"
                        f" --steps {{steps}} --backend {backend} --quiet", f"{folder}/lstm.pt"))
    return steps


def _vision(variants, scale: dict) -> list[Step]:
    # the training files start at the home posture, as a rollout does (`--hand-start home`; sections 17-18:
    # a float encoder read the grasp's roll off the arm of a `grasp` file's frame 0, 56 % -> 96 % test)
    steps = [_DATA, Step("data-many", "data synth -o {d}/many.h5 --episodes {many} --val-every {many_val} "
                                      "--length {length} --seed 1 --preset {preset} --recovery-rate {recovery_rate} "
                                      "--hand-start home --quiet", "many.h5"),
             Step("data-scenes", "data synth -o {d}/scenes.h5 --episodes {scenes} --val-every 5 --length 20 "
                                 "--seed 7 --preset {preset} --quiet", "scenes.h5"),
             # many first frames for the plan stages: each short demonstration teaches the plan once
             Step("data-first", "data synth -o {d}/first.h5 --episodes {first} --val-every {first_val} --length 20 "
                                "--seed 23 --preset {preset} --recovery-rate {recovery_rate} --hand-start home --quiet",
                                "first.h5")]
    for v in variants:
        steps.append(Step(f"dcae-{v}", _DCAE.format_map(_Keep(v=v)) + " --data {d}/many.h5 -o {d}/runs/" + v
                          + " --aux-weight {aux_weight} --epochs {vis_epochs} --frames-per-epoch {vis_frames}",
                          f"runs/{v}/model.pt", resumable=True))
        # the whole encoder, convolutions included, taught the plan from each demonstration's first frame,
        # the one the LSTM's read-out sees (--feature-hold 1), the reconstruction a regulariser on those
        # frames (section 16: the 64 features hold the towel's yaw to 3.2 degrees where the dense layers
        # alone left 4.7, the corner read-back 1.23 cm); in rounds of cplan_epochs, each from the last at
        # its own starting rate (section 17: a second round, 3e-4, took validation 44/50 -> 46/50)
        prev = f"runs/{v}"
        for k, lr in enumerate(scale["cplan_lrs"]):
            name = f"{v}-cplan" + (str(k + 1) if k else "")
            steps.append(Step(f"dcae-{name}", f"train dcae --variant {v} --preset {{preset}} --data {{d}}/first.h5 "
                              f"-o {{d}}/runs/{name} --init-from {{d}}/{prev} --aux-weight 1 --aux-target plan "
                              "--aux-frames 1 --taught-frames-only --epochs {cplan_epochs} --batch-size {cplan_batch} "
                              f"--lr {lr:g} --lr-schedule cosine --lr-min 1e-5 --threads {{threads}} --quiet",
                              f"runs/{name}/model.pt", resumable=True))
            prev = f"runs/{name}"
        # then its dense layers for the plan alone (motion/dense_tune.py: the convolutions frozen, their
        # outputs cached): validation closed loop 43/50 -> 44/50 (section 16)
        steps.append(Step(f"dcae-{v}-plan", f"train dcae --variant {v} --preset {{preset}} --data {{d}}/first.h5 "
                          f"-o {{d}}/runs/{v}-plan --init-from {{d}}/{prev} --aux-weight 1 --dense-only "
                          "--aux-target plan --aux-frames 1 --epochs {plan_epochs} --batch-size 64 "
                          "--lr-schedule cosine --lr-min 0 --threads {threads} --quiet",
                          f"runs/{v}-plan/model.pt", resumable=True))
        steps += _ensemble(f"lstm-{v}", _LSTM + f" --encoder {{d}}/runs/{v}-plan --data {{d}}/many.h5 "
                           f"--epochs {{many_lstm_epochs}} --batch-size {{many_lstm_batch}} --val-every 5 "
                           f"{VISION_MOTION} {VISION_INPUT}", f"runs/{v}-lstm", scale, _backend(v))
    # the oracle through the image LSTMs' own recipe, its plan read out of frame 0's towel state: with
    # --plan-teacher their weights are the same (train readout), so oracle against PB is the read-out's cost
    # alone (section 14: 48/50 and 49/50 merged, where section 8's oracle recipe gave 45/50)
    steps += _tests(variants, "runs/{v}-lstm", "many.h5", "{many_lstm_epochs}", "{many_lstm_batch}",
                    f"{VISION_MOTION} {VISION_INPUT}", scale)
    cplans = [f"-cplan{k + 1 if k else ''}" for k in range(len(scale["cplan_lrs"]))]
    steps.append(Step("readback", "eval readback " + " ".join(f"{{d}}/runs/{v}{stage}" for v in variants
                                                             for stage in ("", *cplans, "-plan"))
                      + " --data {d}/scenes.h5 --probe both -o {d}/readback", "readback/readback.json"))
    if "pb" in variants:
        steps.append(Step("policy", "export {d}/runs/pb-lstm --format policy -o {d}/policy", "policy/bundle.pbb"))
    return steps


_DATA = Step("data", "data synth -o {d}/demos.h5 --episodes {episodes} --length {length} --seed 0 "
                     "--preset {preset} --quiet", "demos.h5")


def _tests(variants, policy: str, oracle_data: str, oracle_epochs: str, oracle_batch: str,
           motion: str = "", ensemble: dict | None = None) -> list[Step]:
    """What every recipe ends with: the closed loop of each policy (`policy`: its folder, {v} the
    variant), the oracle diagnostic (synth/oracle.py) trained on `oracle_data` with the recipe's
    LSTM options `motion` (an ensemble chosen as _ensemble does where `ensemble`, the scale, is given), and the
    paper's open-loop test on the 75-scene set."""
    steps = [Step(f"rollout-{v}", _ROLL + f" --policy {{d}}/{policy.format(v=v)} --backend {_backend(v)} "
                  f"-o {{d}}/rollouts/{v}", f"rollouts/{v}/rollouts.json") for v in variants]
    oracle = _LSTM + f" --encoder oracle --data {{d}}/{oracle_data} --epochs {oracle_epochs} --batch-size {oracle_batch}" \
        + (f" {motion}" if motion else "")
    if ensemble:
        steps += _ensemble("lstm-oracle", oracle, "runs/oracle-lstm", ensemble, "oracle")
    else:
        steps.append(Step("lstm-oracle", oracle + " -o {d}/runs/oracle-lstm", "runs/oracle-lstm/lstm.pt",
                          resumable=True))
    steps += [Step("rollout-oracle", _ROLL + " --policy {d}/runs/oracle-lstm --backend oracle -o {d}/rollouts/oracle",
                   "rollouts/oracle/rollouts.json")]
    steps.append(Step("eval-lstm", "eval lstm " + " ".join(f"{{d}}/{policy.format(v=v)}" for v in variants)
                      + " --data {d}/demos.h5 -o {d}/eval-lstm --quiet", "eval-lstm/lstm.json"))
    return steps


class _Keep(dict):
    """format_map that fills some keys and keeps the other {placeholders} for later."""
    def __missing__(self, key):
        return "{" + key + "}"


def _backend(variant: str) -> str:
    return "torch" if variant == "fp" else "cpu"     # float encoders have no bit-exact CPU path


_MJ_ROLL = _ROLL + " --world mujoco --seed 7 --gripper-rule threshold"
# the LSTM's gripper: without these, its command for a grasp whose moment varies from episode to
# episode settles at the mean (0.44 with the oracle) and never closes in the closed loop
_MJ_LSTM = " --event-weight 4 --gripper-weight 4 --binary-gripper"
# the controls of the MuJoCo closed loop, each the PB policy shown something else (runtime/views.py),
# and its camera's imperfections; mean_replay looks at nothing
_MJ_VIEWS = {"constant_frame": "--view grey", "first_frame_only": "--view first", "noise8": "--frame-noise 8",
             "bright0.8": "--brightness 0.8", "bright1.2": "--brightness 1.2"}


def _mujoco(variants, scale: dict) -> list[Step]:
    """The paper's recipe in the MuJoCo world: recordings with recoveries (the hand starts at
    home), the encoder's reconstruction with a light motion head beside it, trained on frames
    shown as a camera might (--camera-augment: noise up to 8 grey levels, brightness x 0.8-1.2,
    the reconstruction target clean), the LSTM reading every
    frame's features (no plan held from frame 0), the oracle on the cloth's hidden state, then the
    closed loop on 50 new scenes for each policy and control, and the open-loop test."""
    steps = [Step("data-mj", "data synth --world mujoco -o {d}/mj.h5 --episodes {mj_episodes} --val-every 3 "
                             "--length {length} --seed 1 --recovery-rate {recovery_rate} --preset {preset} "
                             "--workers {workers} --quiet", "mj.h5")]
    for v in variants:
        steps.append(Step(f"dcae-{v}", _DCAE.format_map(_Keep(v=v)) + " --data {d}/mj.h5 -o {d}/runs/" + v
                          + " --epochs {mj_dcae_epochs} --frames-per-epoch {mj_dcae_frames} --aux-weight {aux_weight}"
                          " --camera-augment 8",
                          f"runs/{v}/model.pt", resumable=True))
        steps.append(Step(f"lstm-{v}", _LSTM + f" --encoder {{d}}/runs/{v} --data {{d}}/mj.h5 -o {{d}}/runs/{v}-lstm"
                          " --epochs {mj_lstm_epochs} --batch-size {mj_lstm_batch}" + _MJ_LSTM, f"runs/{v}-lstm/lstm.pt",
                          resumable=True))
        steps.append(Step(f"rollout-{v}", _MJ_ROLL + f" --policy {{d}}/runs/{v}-lstm --backend {_backend(v)} "
                          f"-o {{d}}/rollouts/{v}", f"rollouts/{v}/rollouts.json"))
    steps.append(Step("lstm-oracle", _LSTM + " --encoder oracle --data {d}/mj.h5 -o {d}/runs/oracle-lstm"
                      " --epochs {mj_lstm_epochs} --batch-size {mj_lstm_batch}" + _MJ_LSTM, "runs/oracle-lstm/lstm.pt",
                      resumable=True))
    steps.append(Step("rollout-oracle", _MJ_ROLL + " --policy {d}/runs/oracle-lstm --backend oracle "
                      "-o {d}/rollouts/oracle", "rollouts/oracle/rollouts.json"))
    steps.append(Step("rollout-mean_replay", "rollout --episodes {roll_episodes} --steps {steps} --quiet --world mujoco "
                      "--seed 7 --policy {d}/mj.h5 --backend mean-replay "
                      "-o {d}/rollouts/mean_replay", "rollouts/mean_replay/rollouts.json"))
    if "pb" in variants:
        steps += [Step(f"rollout-{name}", _MJ_ROLL + f" --policy {{d}}/runs/pb-lstm --backend cpu {flags} "
                       f"-o {{d}}/rollouts/{name}", f"rollouts/{name}/rollouts.json") for name, flags in _MJ_VIEWS.items()]
    steps.append(Step("eval-lstm", "eval lstm " + " ".join(f"{{d}}/runs/{v}-lstm" for v in variants)
                      + " --data {d}/mj.h5 -o {d}/eval-lstm --quiet", "eval-lstm/lstm.json"))
    if "pb" in variants:
        steps.append(Step("policy", "export {d}/runs/pb-lstm --format policy -o {d}/policy", "policy/bundle.pbb"))
    return steps


RECIPES = {"paper": _paper, "beyond-paper": _beyond, "vision": _vision, "mujoco": _mujoco}
DESCRIPTIONS = {
    "paper": "the paper's recipe on 50 training scenes (docs/reproduction.md)",
    "beyond-paper": "issue 16: 400 training scenes, the encoder fine-tuned on them, DAgger with the scripted operator",
    "mujoco": "the paper's recipe in the MuJoCo cloth world: an LSTM that reads every frame, the oracle, "
              "the controls (mean replay, constant frame, frame 0 only) and the camera's noise and brightness",
    "vision": "issue 21: recoveries, the encoder taught the plan from 12,000 first frames, the 4 of 6 LSTM seeds that fold most on validation scenes merged; read-back and a policy pack",
}


def steps_of(name: str, scale: str, folder: str, variants: tuple[str, ...]) -> list[tuple[Step, list[str]]]:
    if name not in RECIPES:
        raise PbdcaeError(f"recipe {name!r}: unknown, expected one of {', '.join(RECIPES)}")
    if scale not in SCALES:
        raise PbdcaeError(f"scale {scale!r}: unknown, expected one of {', '.join(SCALES)}")
    bad = [v for v in variants if v not in ("pb", "fp", "fb")]
    if bad or not variants or len(set(variants)) != len(variants):
        raise PbdcaeError(f"variants {','.join(variants)!r}: expected distinct names among pb, fp, fb")
    keys = dict(SCALES[scale], d=folder)
    return [(s, shlex.split(s.argv.format(**keys))) for s in RECIPES[name](variants, SCALES[scale])]


def run_recipe(name: str, folder: str, run, scale: str = "full", variants: tuple[str, ...] = ("pb", "fp"),
               resume: bool = False, force: bool = False, echo=print) -> dict:
    """Runs the recipe's steps not yet done in `folder`; run(argv) -> exit status is the command
    runner (the CLI's run_step, which raises a step's error), passed in so that the recipes import
    nothing above them.  A step's error is one line naming the recipe and the step."""
    steps = steps_of(name, scale, folder, variants)
    with resumable_folder(folder, "recipe.json"):
        return _run_steps(name, folder, run, scale, variants, steps, resume, force, echo)


def _run_steps(name: str, folder: str, run, scale: str, variants, steps, resume: bool, force: bool, echo) -> dict:
    state_path = os.path.join(folder, "recipe.json")
    want = {"format": RECIPE_FORMAT, "recipe": name, "scale": scale, "variants": list(variants)}
    if os.path.exists(state_path):
        with open(state_path) as f:
            state = json.load(f)
        if resume:
            diff = [k for k in ("recipe", "scale", "variants") if state.get(k) != want[k]]
            if diff:
                raise PbdcaeError(f"{diff[0]} {want[diff[0]]!r}: {state_path} is another recipe's folder ({diff[0]} "
                                  f"{state.get(diff[0])!r}); `resume` continues only the recipe recorded")
        elif not force:
            raise PbdcaeError(f"{state_path}: already exists (use `resume` to continue or `force` to restart)")
        else:
            shutil.rmtree(folder)
            state = None
    else:
        if resume:
            raise PbdcaeError(f"{state_path}: nothing to resume")
        if os.path.isdir(folder) and os.listdir(folder):
            raise PbdcaeError(f"{folder}: exists and is not a recipe folder (no recipe.json); "
                              f"name a new or empty folder")
        if os.path.exists(folder) and not os.path.isdir(folder):
            raise PbdcaeError(f"{folder}: exists and is not a folder")
        state = None
    if state is None:
        os.makedirs(folder, exist_ok=True)
        state = {**want, "done": []}
        write_json_atomic(state_path, state)
    for step, argv in steps:
        if step.name in state["done"]:
            continue
        out = os.path.join(folder, step.done_file)
        started = os.path.exists(os.path.dirname(out)) if step.resumable else os.path.exists(out)
        if step.resumable and started and _has_checkpoint(os.path.dirname(out)):
            argv = argv + ["--resume"]
        elif os.path.exists(out) or (not step.resumable and started):
            argv = argv + ["--force"]
        echo(f"recipe {name} [{scale}], step {step.name}: pbdcae-gen {shlex.join(argv)}")
        try:
            failed = run(argv) != 0
        except PbdcaeError as exc:          # the step's own line, with the step named: one line
            raise PbdcaeError(f"recipe {name}: step {step.name}: {exc} (fix it and run again with `resume`)") from None
        except OSError as exc:
            raise PbdcaeError(f"recipe {name}: step {step.name}: {exc.filename + ': ' if exc.filename else ''}"
                              f"{exc.strerror or exc} (fix it and run again with `resume`)") from None
        if failed:
            raise PbdcaeError(f"recipe {name}: step {step.name} failed (its error is above); "
                              f"fix it and run again with `resume`")
        if step.name.startswith("dagger-"):
            _link_final(os.path.dirname(out))
        state["done"].append(step.name)
        write_json_atomic(state_path, state)
    return state


def _has_checkpoint(run_dir: str) -> bool:
    return any(os.path.isfile(os.path.join(run_dir, f)) for f in ("model.pt", "lstm.pt", "dagger.json"))


def _link_final(dagger_dir: str) -> None:
    """dagger/<v>/final: the last round's LSTM run (a relative symlink), and the done marker."""
    with open(os.path.join(dagger_dir, "dagger.json")) as f:
        result = json.load(f)["result"]
    link = os.path.join(dagger_dir, "final")
    if os.path.lexists(link):
        os.unlink(link)
    os.symlink(os.path.relpath(result, dagger_dir), link)
    write_json_atomic(os.path.join(dagger_dir, "dagger.json.done"), {"result": result})
