"""Diagnostic (the vision policy study): how precisely must the features locate the corner?  The oracle
policy (an ensemble or one run of `train lstm --encoder oracle`) rolled out with the corner it is
given offset, per scene, by a fixed 2-D Gaussian error whose mean length is MEAN_CM (what `eval
readback` reports: the mean distance), like a read-back error that the static towel keeps for the
whole approach.  The opposite corner, the grasp flag and the fold angle stay exact.  Uses the
demonstrator's hidden state; not a recipe.

    python benchmarks/issue21/noisy_corner.py RUN OUT.json MEAN_CM [MEAN_CM ...] [--seed 0] [--episodes 50]
"""
import argparse, json, math, time
import numpy as np, torch
from pbdcae_gen.runtime.policy import Policy
from pbdcae_gen.runtime.rollout import rollout

torch.set_num_threads(1)
ap = argparse.ArgumentParser()
ap.add_argument("run"); ap.add_argument("out"); ap.add_argument("mean_cm", type=float, nargs="+")
ap.add_argument("--seed", type=int, default=0); ap.add_argument("--episodes", type=int, default=50)
a = ap.parse_args()


class Offset:
    """The oracle encoder with the corner (features 0, 1; m) offset by one draw per scene."""
    def __init__(self, inner, mean_m):
        self.inner, self.sigma = inner, mean_m / math.sqrt(math.pi / 2)   # E|N(0, s^2 I_2)| = s sqrt(pi/2)
        self.path = getattr(inner, "path", "oracle")

    def bind(self, demo):
        self.inner.bind(demo)
        self.d = np.random.default_rng([demo.seed, 0x5C]).normal(0, self.sigma, 2).astype(np.float32)

    def __call__(self, frame):
        f = self.inner(frame).copy()
        f[:2] += self.d
        return f


rows = []
for m in a.mean_cm:
    pol = Policy.from_run(a.run, "oracle")
    pol.encode = pol.loop.encode = Offset(pol.encode, m / 100)     # bind_scene and the loop both call it
    t0 = time.time()
    s = rollout(pol, a.episodes, a.seed, 480, pol.height, pol.width, None, progress=False)
    rows.append({"mean_offset_cm": m, "successes": s["successes"], "episodes": a.episodes,
                 "wall_s": round(time.time() - t0, 1)})
    print(rows[-1], flush=True)
json.dump({"policy": a.run, "seed": a.seed, "steps": 480, "offset": "per scene, 2-D Gaussian, mean length as given",
           "rows": rows}, open(a.out, "w"), indent=1)
