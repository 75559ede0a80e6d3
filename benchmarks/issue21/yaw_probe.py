"""Diagnostic (the vision policy study): where a binary encoder loses the towel's yaw.  The right
hand's roll at the grasp, the read-out entry that costs the PB policy most (docs/reproduction.md,
Issue 21 sections 14-15), is the towel's yaw + 45 degrees plus the operator's N(0, 5) noise
(synth/script.py).  This probes, from frame 0 of each episode, the towel's yaw (degrees, from the
scene's seed: diagnostic only, never a training input) and the grasped corner (cm) linearly from
each pool layer's bits and from the encoder's last layer (the integers the host turns into the 64
features), fit on the training episodes and scored on the validation ones.  A layer that holds the
yaw to a few degrees while the last layer does not says the dense layers are the limit; one that
does not says the convolutions are.

    python benchmarks/issue21/yaw_probe.py ENCODER DATA [OUT.json]

ENCODER: a bundle, checkpoint, DCAE run or policy pack (artefacts.open_encoder); DATA: synthetic
recordings (episodes with a `seed`).  Ridge in its dual form (N x N kernel; N = training episodes),
the penalty chosen by closed-form leave-one-out on the training episodes from a fixed grid.
"""
import json
import sys

import numpy as np

from pbdcae_gen.artefacts import open_encoder
from pbdcae_gen.data.demofile import open_demos
from pbdcae_gen.runtime.cpu_encoder import CpuEncoder
from pbdcae_gen.synth.scene import scene_towel
from pbdcae_gen.synth.script import grasp_corner

ALPHAS = (1e-2, 1e-1, 1.0, 10.0, 100.0, 1e3, 1e4)


def dual_ridge(tx, ty, vx):
    """Predictions for vx of the ridge fit on (tx, ty), its penalty by leave-one-out (hat-matrix form)."""
    mu, sd = tx.mean(0), tx.std(0) + 1e-6
    tx, vx = (tx - mu) / sd, (vx - mu) / sd
    ym = ty.mean(0)
    k = tx @ tx.T
    ev, evec = np.linalg.eigh(k)
    best = None
    for a in ALPHAS:
        # H = K (K + a I)^-1 = V diag(ev / (ev + a)) V^T; LOO residual = r_i / (1 - H_ii)
        shrink = ev / (ev + a)
        h = (evec * shrink) @ evec.T
        r = (ty - ym) - h @ (ty - ym)
        loo = np.mean((r / (1 - np.diag(h))[:, None]) ** 2)
        if best is None or loo < best[0]:
            best = (loo, a)
    a = best[1]
    coef = evec @ ((evec.T @ (ty - ym)) / (ev + a)[:, None])
    return ym + (vx @ tx.T) @ coef, a


def main():
    enc_path, data = sys.argv[1:3]
    out = sys.argv[3] if len(sys.argv) > 3 else None
    bundle, _ = open_encoder(enc_path)
    enc = CpuEncoder(bundle, threads=1)
    layers = [lay.name for lay in bundle.layers if lay.name.startswith("pool")] + [bundle.layers[-1].name]
    rows = {}
    with open_demos(data) as demos:
        for split in ("train", "val"):
            xs = {n: [] for n in layers}
            yaw, corner = [], []
            for name in demos.names(split):
                seed = int(demos.attrs(name)["seed"])
                got = enc.run_layers(demos.frames(name, slice(0, 1))[0])
                for n in layers:
                    xs[n].append(got[n].reshape(-1).astype(np.float32))
                yaw.append(np.degrees(scene_towel(seed).yaw))
                corner.append(100 * grasp_corner(seed))
            rows[split] = ({n: np.stack(v) for n, v in xs.items()}, np.array(yaw)[:, None], np.array(corner))
    (tx, tyaw, tc), (vx, vyaw, vc) = rows["train"], rows["val"]
    result = {"encoder": enc_path, "data": data, "train_episodes": len(tyaw), "val_episodes": len(vyaw),
              "yaw_std_deg": float(vyaw.std()), "corner_mean_baseline_cm": float(np.hypot(*(vc - tc.mean(0)).T).mean()),
              "layers": {}}
    print(f"{enc_path}: {len(tyaw)} training / {len(vyaw)} validation episodes of {data}; towel yaw std "
          f"{vyaw.std():.2f} deg, corner mean baseline {result['corner_mean_baseline_cm']:.2f} cm")
    for n in layers:
        keep = tx[n].std(0) > 0                     # constant bits carry nothing and break the scaling
        py, ay = dual_ridge(tx[n][:, keep], tyaw, vx[n][:, keep])
        pc, ac = dual_ridge(tx[n][:, keep], tc, vx[n][:, keep])
        r = {"width": int(tx[n].shape[1]), "yaw_rms_deg": float(np.sqrt(np.mean((py - vyaw) ** 2))),
             "corner_cm": float(np.hypot(*(pc - vc).T).mean()), "alpha_yaw": ay, "alpha_corner": ac}
        result["layers"][n] = r
        print(f"  {n:>8} ({r['width']:>6} values): yaw {r['yaw_rms_deg']:.2f} deg RMS, corner {r['corner_cm']:.2f} cm")
    if out:
        with open(out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
