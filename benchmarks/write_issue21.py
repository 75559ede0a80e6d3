"""Adds issue 21's measurements (the vision recipe) to docs/reproduction.json, read from the run
folders (nothing typed in).

    python benchmarks/write_issue21.py --root /path/to/study [--out docs/reproduction.json]

Expects under ROOT the layout of `pbdcae-gen recipe run vision -o ROOT` (docs/reproduction.md,
"Issue 21"), whatever part of it exists:
  runs/<v>/ (train dcae; runs/pb-cplan, pb-cplan2: the whole encoder taught the plan, two rounds; runs/pb-plan: its dense-only
  plan stage; runs/pb-dense: the dense stage of recipes before session 13), runs/<v>-lstm/ and
  runs/oracle-lstm/ (train lstm): log.csv, run.json
  rollouts/<v>/rollouts.json, rollouts/oracle/rollouts.json    closed loop, 50 new scenes
  readback/readback.json                                        eval readback on new scenes
  eval-lstm/lstm.json                                           the paper's open-loop test (75-scene set)
  variants/<name>/lstm/ + variants/<name>/roll/rollouts.json    the motion-model variants measured on
                                                                the oracle (names and what they are: VARIANTS)
  ensembles/<name>.json                                         ensembles' closed loops (ENSEMBLES)
Missing pieces are left out of the JSON, not invented.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform

VARIANTS = {
    "oracle-paper": "oracle LSTM, the paper's LSTM recipe, recovery data",
    "oracle-event": "oracle LSTM, --event-weight 4, recovery data",
    "oracle-first-event": "oracle LSTM, --feature-norm first --event-weight 4, recovery data",
    "oracle-residual-event": "oracle LSTM, --head residual --event-weight 4, recovery data",
    "oracle-first": "oracle LSTM, --feature-norm first, recovery data",
    "oracle-first-event10-w5": "oracle LSTM, --feature-norm first --event-weight 10 --event-window 5, recovery data",
    "oracle-first-event-dagger1": "oracle-first-event + 1 DAgger round (50 rollouts, --expert-mix 0.5, 10 epochs)",
    "oracle-first-event-dagger2": "oracle-first-event + 2 DAgger rounds (50 rollouts each, --expert-mix 0.5, 10 epochs)",
    "oracle-first-event-g12": "oracle-first-event + --gripper-weight 12",
    "oracle-first-event-g40": "oracle-first-event + --gripper-weight 40",
    "oracle-first-event-lead6": "oracle-first-event + --gripper-lead 6",
    "oracle-first-event-lead12": "oracle-first-event + --gripper-lead 12",
    "oracle-first-event-s1": "oracle-first-event, --seed 1",
    "oracle-first-event-binary": "oracle-first-event + --binary-gripper, rolled out with --gripper-rule raw",
    "oracle-first-event-binary-threshold": "oracle-first-event + --binary-gripper, rolled out with --gripper-rule threshold",
    "oracle-first-event-binary-s1": "oracle-first-event + --binary-gripper, --seed 1, rolled out with --gripper-rule raw",
    "oracle-first-event-s2": "oracle-first-event, --seed 2",
    "oracle-first-event-s3": "oracle-first-event, --seed 3",
    "oracle-first-event-chunk24": "oracle-first-event + --chunk 24 (action-chunk auxiliary head, weight 1)",
    "oracle-first-event-chunk24-s1": "oracle-first-event + --chunk 24, --seed 1",
    "oracle-recipe-ensemble4": "train ensemble of oracle-first-event seeds 0, 1, 2, 3 (what recipe run vision trains)",
    "oracle-recipe-ensemble4-scenes1": "the same ensemble on the 50 scenes of rollout seed 1",
    "oracle-ensemble6": "train ensemble of oracle-first-event seeds 0-3 and oracle-first-event-chunk24 seeds 0, 1",
    "pb-s0": "PB LSTM, oracle-first-event's recipe on enc_w1d (section 5's encoder), seed 0, --backend cpu",
    "pb-s1": "the same, seed 1",
    "pb-s2": "the same, seed 2",
    "pb-ensemble3": "train ensemble of pb-s0, pb-s1, pb-s2, --backend cpu",
    "oracle-select4": "train ensemble --select 4 of oracle-first-event seeds 0-3 and -chunk24 seeds 0, 1: the four "
                      "that fold most on 50 validation scenes (rollout seed 100), reported on the scenes of seed 0",
    "oracle-select4-scenes1": "the same ensemble on the 50 scenes of rollout seed 1",
    "oracle-first-event-s4": "oracle-first-event, --seed 4",
    "oracle-select4of7": "the four of seven candidates (oracle-select4's six and oracle-first-event-s4) that fold most "
                         "on the validation scenes of rollout seed 100, merged; scenes of seed 0",
    "oracle-select4of7-scenes1": "the same ensemble on the 50 scenes of rollout seed 1",
    "pb-feature-head-s0": "PB LSTM, oracle-first-event's recipe + --feature-head on enc_w1d (its motion head's 24 "
                          "outputs as the LSTM's features), seed 0, --backend cpu (pb-s0 without the projection)",
    "pb-feature-head-s1": "the same, seed 1",
    "pb-feature-head-ensemble2": "train ensemble of pb-feature-head-s0 and -s1, --backend cpu",
    # session 6: the plan read-out (train lstm --plan-head) as the LSTM's input, on enc_w1d, --backend cpu
    "pb-plan-hold10-s0": "PB LSTM, pb-feature-head's recipe with --plan-head --feature-hold 10 in place of "
                         "--feature-head (trained on the read-out), seed 0",
    "pb-plan-hold10-s1": "the same, seed 1",
    "pb-plan-teacher-hold10-s0": "PB LSTM, --plan-head --feature-hold 10 --plan-teacher (trained on the recorded "
                                 "plans, the read-out at run time), seed 0",
    "pb-plan-teacher-hold10-s1": "the same, seed 1",
    "pb-plan-teacher-hold10-ensemble2": "train ensemble of pb-plan-teacher-hold10-s0 and -s1",
    "pb-plan-teacher-hold1-s0": "PB LSTM, --plan-head --feature-hold 1 --plan-teacher (the read-out of frame 0 "
                                "alone), seed 0",
    "pb-plan-teacher-hold1-s1": "the same, seed 1",
    "pb-plan-teacher-hold1-ensemble2": "train ensemble of pb-plan-teacher-hold1-s0 and -s1",
    # session 7: the same LSTM recipe on enc_p1, enc_w1d's dense layers taught the frame-0 plan
    # (train dcae --dense-only --aux-target plan --aux-frames 1), --backend cpu
    "pb-plan-encoder-s0": "PB LSTM, pb-plan-teacher-hold1's recipe on enc_p1 (runs/pb-plan), seed 0",
    "pb-plan-encoder-s1": "the same, seed 1",
    "pb-plan-encoder-ensemble2": "train ensemble of pb-plan-encoder-s0 and -s1",
    "pb-plan-encoder-s2": "the same as pb-plan-encoder-s0, seed 2",
    "pb-plan-encoder-ensemble3": "train ensemble of pb-plan-encoder-s0, -s1 and -s2 (models/pb-vision until session 8)",
    "pb-plan-encoder-s3": "the same as pb-plan-encoder-s0, seed 3 (session 8)",
    "pb-plan-encoder-s4": "the same as pb-plan-encoder-s0, seed 4 (session 8)",
    "pb-plan-encoder-ensemble5": "train ensemble of pb-plan-encoder-s0 to -s4, all five (session 8)",
    "pb-plan-encoder-select": "train ensemble --select of pb-plan-encoder-s0 to -s4 by validation rollouts "
                              "(50 scenes of seed 100; session 8)",
    "pb-plan-task-s0": "pb-plan-encoder-s0 with --plan-space task (the fingertip at the grasp and the release; session 8)",
    "pb-plan-relative-s0": "pb-plan-encoder-s0 with --relative-joints (joints from the read-out's grasp pose; session 8)",
    "pb-plan-residual-s0": "pb-plan-encoder-s0 with --head residual (session 8)",
    "pb-plan-relative-residual-s0": "pb-plan-encoder-s0 with --relative-joints --head residual (session 8)",
    "pb-plan-misses-s0": "pb-plan-encoder-s0 with --teacher-misses (the miss taught until it is reopened; session 8)",
    "pb-plan-misses-s1": "the same, seed 1",
    "pb-plan-misses-s2": "the same, seed 2",
    "pb-plan-misses-ensemble2": "train ensemble of pb-plan-misses-s0 and -s1",
    "pb-plan-misses-ensemble3": "train ensemble of pb-plan-misses-s0, -s1 and -s2, all three (models/pb-vision from session 8)",
    # session 9: two more seeds, and the shipped pack chosen among four merges by validation rollouts
    "pb-plan-misses-s3": "pb-plan-misses-s0's recipe, seed 3 (session 9)",
    "pb-plan-misses-s4": "the same, seed 4 (session 9)",
    "pb-plan-misses-ensemble5": "train ensemble of pb-plan-misses-s0 to -s4, all five (session 9)",
    "pb-plan-misses-select4": "train ensemble --select 4 of pb-plan-misses-s0 to -s4 by 50 validation scenes of "
                              "rollout seed 100 (session 9)",
    "pb-plan-misses-select3": "the three of pb-plan-misses-select4's candidates that fold most on its validation "
                              "scenes, merged (session 9)",
    "pb-plan-misses-ensemble3-val": "pb-plan-misses-ensemble3 on the 50 validation scenes of rollout seed 100",
    "pb-plan-misses-ensemble5-val": "pb-plan-misses-ensemble5 on the validation scenes of seed 100",
    "pb-plan-misses-select4-val": "pb-plan-misses-select4 on the validation scenes of seed 100 (its members were "
                                  "chosen on them: not a test)",
    "pb-plan-misses-select3-val": "pb-plan-misses-select3 on the validation scenes of seed 100 (chosen on them)",
    "oracle-misses-s0": "oracle-first-event + --teacher-misses (the oracle's corner at each miss until it is "
                        "reopened, in the training episodes; session 9)",
    "oracle-misses-s1": "the same, seed 1",
    "fp-plan-misses-s0": "FP LSTM, pb-plan-misses-s0's recipe on fp_p1 (the FP encoder through the same dense and "
                         "plan stages), --backend torch, seed 0 (session 9)",
    "fp-plan-misses-s1": "the same, seed 1",
    "fp-plan-misses-ensemble2": "train ensemble of fp-plan-misses-s0 and -s1, --backend torch",
    # session 11: the PB pack's recipe on the oracle (--encoder oracle --plan-head --feature-hold 1 --plan-teacher
    # --teacher-misses), whose LSTMs are the PB seeds' bit for bit; and read-outs refit by `train readout`
    "oracle-plan-s0": "oracle LSTM through pb-plan-misses-s0's recipe (--plan-head --feature-hold 1 --plan-teacher "
                      "--teacher-misses: the plan read out of frame 0's towel state), seed 0 (session 11)",
    "oracle-plan-s1": "the same, seed 1",
    "oracle-plan-s2": "the same, seed 2",
    "oracle-plan-s3": "the same, seed 3",
    "oracle-plan-s4": "the same, seed 4",
    "oracle-plan-s0-val": "oracle-plan-s0 on the validation scenes of seed 100",
    "oracle-plan-s1-val": "oracle-plan-s1 on the validation scenes of seed 100",
    "oracle-plan-s2-val": "oracle-plan-s2 on the validation scenes of seed 100",
    "oracle-plan-s3-val": "oracle-plan-s3 on the validation scenes of seed 100",
    "oracle-plan-s4-val": "oracle-plan-s4 on the validation scenes of seed 100",
    "oracle-plan-ensemble5": "train ensemble of oracle-plan-s0 to -s4 (the LSTM of models/pb-vision, with the "
                             "oracle's read-out)",
    "oracle-plan-ensemble5-val": "oracle-plan-ensemble5 on the validation scenes of seed 100",
    "oracle-plan-ensemble5-scenes1": "oracle-plan-ensemble5 on a third scene set, the 50 scenes of rollout seed 1",
    "pb-readout-enc-q1-val": "train readout --policy models/pb-vision --encoder enc_q1 (training: enc_q1's; a PB encoder taught the plan from "
                             "its first 10 frames beside the reconstruction, from scratch), validation scenes",
    "pb-pack-scenes1": "models/pb-vision (the same LSTM with the PB read-out) on the 50 scenes of rollout seed 1",
    "oracle-plan-ensemble2": "train ensemble of oracle-plan-s0 and -s1",
    "oracle-plan-ensemble2-val": "oracle-plan-ensemble2 on the validation scenes of seed 100",
    "pb-readout-h1-val": "train readout --policy models/pb-vision --data many_rec.h5 (its own read-out, fit again), "
                         "validation scenes of seed 100",
    "pb-readout-h3-val": "the same with --feature-hold 3 (the read-out of frames 0-2 averaged)",
    "pb-readout-h6-val": "the same with --feature-hold 6",
    "pb-readout-r003-val": "the same as pb-readout-h1 with --plan-ridge 0.03",
    "pb-readout-r03-val": "the same as pb-readout-h1 with --plan-ridge 0.3",
}
# diagnostics/<name>.json: summaries written by benchmarks/issue21/*.py (not product recipes)
DIAGNOSTICS = {
    "close_classifier": "oracle-first-event's joints with a state-based gripper classifier "
                        "(benchmarks/issue21/close_classifier.py, closings 8 steps early), then DAgger rounds on the classifier",
    "close_classifier_lead0": "the same classifier trained on the recorded gripper (no lead), no DAgger",
    "noisy_corner": "oracle-select4 with the corner it is given offset per scene by a 2-D Gaussian of the mean "
                    "length given (benchmarks/issue21/noisy_corner.py; scenes of seed 0)",
    "temporal_readback": "the corner read back from enc_w1d's features on many_rec.h5 by ridge fits on 340 "
                         "scenes, over the approach (benchmarks/issue21/temporal_readback.py)",
    "expert_gripper": "oracle-first-event's joints with the scripted operator's gripper decision at every "
                      "visited state (benchmarks/issue21/expert_gripper.py)",
    "plan_readout": "the plan read-out (motion/plan_head.py) from enc_w1d's features on many_rec.h5's 25 "
                    "validation episodes, grasp and release tips in cm (benchmarks/issue21/plan_readout.py)",
    "plan_readout_closed_loop": "the held read-out pb-plan-teacher-hold10-s1 sees in its own closed loop after 1, 5 "
                                "and 12 steps, grasp tip against the corner, cm (benchmarks/issue21/plan_readout_closed_loop.py)",
    "plan_readout_closed_loop_hold1": "the same for pb-plan-teacher-hold1-s1 (frame 0 alone)",
    "plan_readout_frame0_enc_w1d": "ridge read-outs of the grasp joints from frame 0's features, FC1 bits and last "
                                   "pool bits of enc_w1d, fit on the first frames of short.h5 and scenes.h5, scored on "
                                   "many_rec.h5's 425 (benchmarks/issue21/plan_readout_frame0.py)",
    "plan_readout_frame0_enc_p1": "the same for enc_p1 (runs/pb-plan)",
    "plan_readout_closed_loop_plan_encoder": "the frame-0 read-out pb-plan-encoder-s0 sees in its own closed loop "
                                             "(benchmarks/issue21/plan_readout_closed_loop.py)",
    "plan_given_p1_s0": "pb-plan-encoder-s0's closed loop given the operator's own plan of each scene in place of its "
                        "read-out (the operator's hidden state; benchmarks/issue21/plan_given_rollout.py)",
    "plan_given_p1_ens2": "the same for pb-plan-encoder-ensemble2",
    "plan_given_task_s0": "the same for pb-plan-task-s0 (its plan in task space; session 8)",
    "plan_given_relative_s0": "the same for pb-plan-relative-s0 (session 8)",
    "plan_given_misses_s0": "the same for pb-plan-misses-s0 (session 8)",
    # session 11: benchmarks/issue21/hybrid_readout.py, models/pb-vision's LSTM on a plan whose given entries
    # are the oracle's read-out (oracle_dims), the others the PB encoder's; validation scenes unless _test
    "hybrid_grasp": "the grasp's 12 joints from the oracle's read-out",
    "hybrid_release": "the release's 12 joints from the oracle's read-out",
    "hybrid_rgrasp": "the right arm's 6 joints at the grasp from the oracle's read-out",
    "hybrid_hroll": "the right hand's roll at the grasp and at the release (plan entries 5, 17) from the oracle's",
    "hybrid_all": "all 24 from the oracle's read-out (the oracle ensemble of the same LSTM)",
    "hybrid_hroll_grasp": "the right hand's roll at the grasp alone (entry 5) from the oracle's read-out",
    "hybrid_hroll_release": "the right hand's roll at the release alone (entry 17) from the oracle's read-out",
    "hybrid_hroll_test": "hybrid_hroll on the test scenes of seed 0",
    "hybrid_grasp_test": "hybrid_grasp on the test scenes of seed 0",
    "same_motion_model": "benchmarks/issue21/same_motion_model.py: models/pb-vision against the five oracle "
                         "plan-recipe seeds merged and given the PB read-out by train readout",
}
# ensembles/<name>.json: benchmarks/issue21/ensemble.py's closed loop of the members' mean (the
# same mean `train ensemble` builds into one LSTM), with the members' own rollouts beside it
ENSEMBLES = {
    "oracle-4": "oracle-first-event seeds 0 and 1 and oracle-first-event-chunk24 seeds 0 and 1, scenes of seed 0",
    "oracle-4-scenes1": "the same ensemble on the 50 scenes of rollout seed 1",
    "oracle-2": "oracle-first-event seeds 0 and 1",
    "oracle-2-chunk": "oracle-first-event-chunk24 seeds 0 and 1",
    "scenes1-oracle-first-event": "one member alone on the scenes of rollout seed 1 (for oracle-4-scenes1)",
    "scenes1-oracle-first-event-s1": "one member alone on the scenes of rollout seed 1",
    "scenes1-oracle-first-event-chunk24": "one member alone on the scenes of rollout seed 1",
    "scenes1-oracle-first-event-chunk24-s1": "one member alone on the scenes of rollout seed 1",
}
RUN_KEYS = ("data", "epochs", "batch_size", "lr", "lr_schedule", "lr_min", "frames_per_epoch", "init_from",
            "aux_weight", "aux_ahead", "foreground_weight", "encoder", "head", "feature_norm", "event_weight",
            "event_window", "variant", "preset", "gripper_weight", "gripper_lead",
            "feature_weight", "binary_gripper", "chunk", "chunk_weight", "feature_head", "plan_head", "plan_ridge",
            "feature_hold", "plan_teacher", "plan_space", "relative_joints", "teacher_misses", "aux_target",
            "aux_frames", "taught_frames_only", "aux_joint_weight", "dense_only", "seed")


def _read(path):
    with open(path) as f:
        return json.load(f)


def _budget(run_dir):
    log, rj = os.path.join(run_dir, "log.csv"), os.path.join(run_dir, "run.json")
    if not (os.path.isfile(log) and os.path.isfile(rj)):
        return None
    with open(log, newline="") as f:
        last = list(csv.DictReader(f))[-1]
    settings = _read(rj)
    keep = {k: settings.get(k) for k in RUN_KEYS if settings.get(k) not in (None, "")}
    return {**keep, "steps": int(last["global_step"]), "wall_s": float(last["wall_s"])}


def _rollout(path, what, budget):
    r = _read(path)
    return {"what": what, "success_rate": r["success_rate"], "successes": r["successes"],
            "episodes": r["episodes"], "steps": r["steps"], "seed": r["seed"], "backend": r["backend"],
            "folded": sum(x["folded"] for x in r["results"]), "training": budget}


def _summaries(folder, names):
    """{name: {"what", and the summary's fields but its per-episode results}} of folder/<name>.json."""
    got = {}
    for name, what in names.items():
        p = os.path.join(folder, f"{name}.json")
        if os.path.isfile(p):
            d = _read(p)
            got[name] = {"what": what, **{k: d[k] for k in d if k != "results"}}
    return got


def _cpu():
    """The CPU model, family/model numbers and widest vector ISA: "AMD EPYC" alone names Zen 2 and Zen 5 alike."""
    info = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                k, _, v = line.partition(":")
                info.setdefault(k.strip(), v.strip())
    except OSError:
        pass
    model = info.get("model name") or platform.processor() or "unknown"
    flags = info.get("flags", "").split()
    isa = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else ""
    fam = f" (family {info['cpu family']}, model {info['model']}{', ' + isa if isa else ''})" if "cpu family" in info else ""
    return f"{model}{fam}, {os.cpu_count()} cores, CPU only (no GPU lent)"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "docs", "reproduction.json"))
    ap.add_argument("--under", default="", help="write the keys under this one key instead of at the top "
                                                "(a later study that must not replace the shipped policy's figures)")
    a = ap.parse_args()
    top = _read(a.out) if os.path.isfile(a.out) else {}
    out = top.setdefault(a.under, {}) if a.under else top
    runs = os.path.join(a.root, "runs")
    success = {}
    for v in ("pb", "fp", "oracle"):
        p = os.path.join(a.root, "rollouts", v, "rollouts.json")
        lstm = os.path.join(runs, f"{v}-lstm")
        if os.path.isfile(p):
            enc = None
            if v != "oracle":
                enc = {"aux": _budget(os.path.join(runs, v))}
                for key, stage in (("dense_only", f"{v}-dense"), ("plan", f"{v}-cplan"), ("plan2", f"{v}-cplan2"),
                                   ("dense_only_plan", f"{v}-plan")):
                    if _budget(os.path.join(runs, stage)):
                        enc[key] = _budget(os.path.join(runs, stage))
            success[v] = {**_rollout(p, f"{v} policy of the vision recipe", _budget(lstm)), "encoder_training": enc}
    if success:
        out["rollout_success_vision"] = success
    variants = {}
    for name, what in VARIANTS.items():
        p = os.path.join(a.root, "variants", name, "roll", "rollouts.json")
        if os.path.isfile(p):
            variants[name] = _rollout(p, what, _budget(os.path.join(a.root, "variants", name, "lstm")))
            sel = os.path.join(a.root, "variants", name, "lstm", "selection.json")
            if os.path.isfile(sel):       # train ensemble --select: the candidates' validation closed loops
                s = _read(sel)
                variants[name]["selection"] = {
                    "seed": s["seed"], "episodes": s["episodes"], "keep": s["select"],
                    "candidates": {os.path.basename(c["run"]): c["successes"] for c in s["candidates"]},
                    "kept": [os.path.basename(m) for m in s["members"]]}
    if variants:
        out["oracle_motion_variants_vision"] = variants
    for key, folder, names in (("diagnostics_vision", "diagnostics", DIAGNOSTICS),
                               ("ensembles_vision", "ensembles", ENSEMBLES)):
        got = _summaries(os.path.join(a.root, folder), names)
        if got:
            out[key] = got
    p = os.path.join(a.root, "readback", "readback.json")
    if os.path.isfile(p):
        rb = _read(p)
        # "pb", "fp": the encoder each policy runs on (runs/<v>-plan, else runs/<v>-dense, else runs/<v>); "all": every row
        rows = {f"{os.path.basename(os.path.realpath(r['encoder']).removesuffix('/model.pt'))}:{r['probe']}": {
            "encoder": os.path.relpath(r["encoder"], a.root), "val_error_cm": round(r["val_error_cm"], 3),
            "mean_baseline_cm": round(r["mean_baseline_cm"], 3), "train_episodes": r["train_episodes"],
            "val_episodes": r["val_episodes"]} for r in rb["results"]}
        readback = {}
        for v in ("pb", "fp"):
            policy_enc = next((os.path.realpath(os.path.join(runs, n)) for n in (f"{v}-plan", f"{v}-dense", v)
                               if os.path.exists(os.path.join(runs, n))), None)
            mine = {r["probe"]: round(r["val_error_cm"], 3) for r in rb["results"]
                    if policy_enc and os.path.realpath(r["encoder"]).removesuffix("/model.pt") == policy_enc}
            if mine:
                readback[v] = mine
        out["corner_readback_cm_vision"] = {**readback, "all": rows}
    p = os.path.join(a.root, "eval-lstm", "lstm.json")
    if os.path.isfile(p):
        ev = _read(p)
        out["joint_err_deg_vision"] = {k: {"joint_rmse_deg": m["joint_rmse_deg"], "episodes": m["episodes"],
                                           "run": os.path.relpath(m["run"], a.root)} for k, m in ev["models"].items()}
        out["joint_err_deg_vision_baselines"] = ev["baselines_joint_rmse_deg"]
    out["vision_machine"] = _cpu()
    with open(a.out, "w") as f:
        json.dump(top, f, indent=2)
        f.write("\n")
    print(json.dumps({k: out[k] for k in out if k.endswith("_vision")}, indent=2))


if __name__ == "__main__":
    main()
