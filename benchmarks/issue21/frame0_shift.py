"""Diagnostic (the vision policy study): is a recording's frame 0 the frame a rollout starts from?
synth/script.scripted_plan gives every step of the operator's right arm the hand roll of its grasp
(the towel's yaw + 45 deg + N(0, 5)), the first one included, and synthesize_episode renders each
frame after its command: a recording's frame 0 shows the hand already turned to the grasp's roll,
where a rollout (Demonstrator.reset) shows the home posture.  An encoder can then read the hand
roll, the operator's noise included, off the arm instead of the towel, and in the closed loop it is
not there.  For the validation episodes of DATA (synthetic: each has its scene's seed) this reads a
policy's plan read-out from the recorded frame 0 and from the reset frame of the same scene, and
compares both with the recorded plan (the hand roll at the grasp, and the right fingertip at the
grasp in the table plane).

    python benchmarks/issue21/frame0_shift.py POLICY DATA [BACKEND] [OUT.json]

POLICY: a policy pack or folder, a float pack (BACKEND torch) or a `train lstm` run; BACKEND
default cpu.  Diagnostic only: the scene seed is the demonstrator's, never a recipe's input.
"""
import json
import sys

import numpy as np

from pbdcae_gen.artefacts import LSTM_RUN, identify
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.robot import JOINT_NAMES
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.synth.kinematics import forward
from pbdcae_gen.synth.scene import Demonstrator
from pbdcae_gen.vision.motion_head import episode_plan

ROLL = JOINT_NAMES.index("r_hand_roll")


def read_plan(pol, frame, joints, gripper) -> np.ndarray:
    pol.reset()
    pol.step(frame, joints, gripper)
    return pol.last_input[:24].astype(np.float64)


def main(policy, data, backend="cpu", out=""):
    pol = Policy.from_run(policy, backend) if identify(policy) == LSTM_RUN else Policy.from_project(policy, backend)
    rows = {"recorded frame 0": [], "reset frame": []}
    pixels = []
    with DemoFile(data) as d:
        for n in d.names("val"):
            plan = episode_plan(d.joints[n], d.gripper[n])
            if plan is None:
                continue
            demo = Demonstrator(d.height, d.width, int(d.attrs(n)["seed"]))
            reset = demo.reset()
            rec = d.frames(n, 0)
            pixels.append(float(np.mean(np.any(rec != reset, axis=2))))
            j0, g0 = np.asarray(d.joints[n][0], np.float32), float(np.ravel(d.gripper[n][0])[0])
            for key, frame in (("recorded frame 0", rec), ("reset frame", reset)):
                got = read_plan(pol, frame, j0, g0)
                tip = 100 * np.linalg.norm(forward("r", got[:6])["tip"][:2] - forward("r", plan[:6])["tip"][:2])
                rows[key].append((got[ROLL] - plan[ROLL], tip, got[ROLL]))
    res = {"policy": policy, "backend": backend, "data": data, "episodes": len(pixels),
           "pixels_differing_frac_mean": round(float(np.mean(pixels)), 4)}
    for key, r in rows.items():
        r = np.array(r)
        res[key] = {"hand_roll_err_rms_deg": round(float(np.sqrt(np.mean(r[:, 0] ** 2))), 3),
                    "grasp_tip_err_cm_mean": round(float(np.mean(r[:, 1])), 3)}
    a, b = np.array(rows["recorded frame 0"]), np.array(rows["reset frame"])
    res["hand_roll_shift_rms_deg"] = round(float(np.sqrt(np.mean((a[:, 2] - b[:, 2]) ** 2))), 3)
    print(json.dumps(res, indent=1))
    if out:
        with open(out, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    if len(sys.argv) < 3 or len(sys.argv) > 5:
        sys.exit(__doc__.strip().splitlines()[-4].strip())
    main(*sys.argv[1:])
