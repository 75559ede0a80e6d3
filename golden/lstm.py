"""numpy-only LSTM motion generator: the step the Zynq's ARM runs (no torch import).

Reads host/lstm.npz of an exported project (docs/format.md, 'Policy files'):

    norm_mean, norm_std           (D,)   z = (x - mean) / std, x = [features, joints, gripper]
    w_ih_<l>, w_hh_<l>, b_ih_<l>, b_hh_<l>   layer l = 0, 1: gates in torch's order i, f, g, o
    fc_w (D, H), fc_b (D,)          y = fc_w h + fc_b
    out_mean, out_std, out_residual (D,), optional: x_{t+1} = out_residual * x_t + y * out_std + out_mean
                                  (absent: the paper's x_{t+1} = y * norm_std + norm_mean)
    feature_scale, feature_shift  (E,)   the encoder's host affine (E = F unless projected)
    feature_proj_w (F, E), feature_proj_b (F,), optional: the LSTM's features are
                                  feature_proj_w f + feature_proj_b of the encoder's E features f
                                  (train lstm --feature-head: the encoder's motion head; --plan-head:
                                  a ridge fit to the recording's grasp and release poses)
    policy_json                   a JSON string (sizes, names, input frame, encoder hash); its optional
                                  "feature_hold" K >= 0: the LSTM sees the mean of the episode's first
                                  K projected feature vectors, held from step K on (FeatureHold)

All arithmetic is float32, as on the board.
"""
from __future__ import annotations

import json

import numpy as np


class LstmFileError(ValueError):
    """A policy file that is missing, incomplete or inconsistent; the message names file and field."""


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return (1.0 / (1.0 + np.exp(-x))).astype(np.float32)


class FeatureHold:
    """The episode's first k feature vectors averaged (a running mean while fewer have been seen)
    and held from then on; k = 0 passes every vector through.  Why: the grasp and release are
    aimed from what the first frames show, before the arm enters the view and moves the towel
    (train lstm --feature-hold).  Float32 sums in step order, so training (hold_rows) and the
    board's loop give the same vectors."""

    def __init__(self, k: int):
        self.k = int(k)
        self.reset()

    def reset(self) -> None:
        self.n, self.acc = 0, None

    def __call__(self, f: np.ndarray) -> np.ndarray:
        f = np.asarray(f, np.float32)
        if self.k == 0:
            return f
        if self.n < self.k:
            self.acc = f.copy() if self.acc is None else (self.acc + f).astype(np.float32)
            self.n += 1
        return (self.acc / np.float32(self.n)).astype(np.float32)


def hold_rows(rows: np.ndarray, k: int) -> np.ndarray:
    """FeatureHold over an episode's (T, F) feature rows, as the runtime sees them step by step."""
    hold = FeatureHold(k)
    return np.stack([hold(r) for r in np.asarray(rows, np.float32)]) if len(rows) else np.asarray(rows, np.float32)


def relative_rows(rows: np.ndarray, n_features: int, n_joints: int) -> np.ndarray:
    """x (..., D) = [features, joints, gripper] with the joints measured from the origin
    features[0:n_joints] ("relative_joints"): with the plan read-out's grasp pose as origin the
    grasp is 0 in every scene (train lstm --relative-joints).  Written once for training and the
    runtime."""
    out = np.array(rows, dtype=np.float32, copy=True)
    out[..., n_features:n_features + n_joints] -= out[..., :n_joints]
    return out


def load_arrays(path: str) -> dict:
    """A policy file's arrays as they are stored (LstmRuntime checks them)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise LstmFileError(f"{path}: no such file") from None
    except Exception as exc:        # empty, truncated or foreign files fail in many ways
        raise LstmFileError(f"{path}: not a readable .npz ({type(exc).__name__}: {exc})") from None


class LstmRuntime:
    def __init__(self, arrays: dict, where: str = "lstm.npz"):
        try:
            self._init(arrays, where)
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
            if isinstance(exc, LstmFileError):
                raise
            raise LstmFileError(f"{where}: malformed policy file ({type(exc).__name__}: {exc})") from None

    def _init(self, arrays: dict, where: str) -> None:
        self.where = where
        need = ["norm_mean", "norm_std", "fc_w", "fc_b", "feature_scale", "feature_shift", "policy_json"]
        missing = [k for k in need if k not in arrays]
        if missing:
            raise LstmFileError(f"{where}: field '{missing[0]}' missing")
        self.info = json.loads(str(arrays["policy_json"]))
        self.layers = int(self.info["layers"])
        self.hidden = int(self.info["hidden"])
        self.dim = int(self.info["features"]) + int(self.info["joints"]) + int(self.info["gripper"])
        f32 = lambda k: np.asarray(arrays[k], dtype=np.float32)      # noqa: E731
        self.mean, self.std = f32("norm_mean"), f32("norm_std")
        self.fc_w, self.fc_b = f32("fc_w"), f32("fc_b")
        self.feature_scale, self.feature_shift = f32("feature_scale"), f32("feature_shift")
        proj = [k for k in ("feature_proj_w", "feature_proj_b") if k in arrays]
        if len(proj) == 1:
            other = ({"feature_proj_w", "feature_proj_b"} - set(proj)).pop()
            raise LstmFileError(f"{where}: field '{other}' missing (the feature projection needs both)")
        self.proj = (f32("feature_proj_w"), f32("feature_proj_b")) if proj else None
        # what the encoder gives: the projection's input width, else the LSTM's own feature count
        self.encoder_features = int(self.info.get("encoder_features", self.info["features"]))
        k = self.info.get("feature_hold", 0)
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise LstmFileError(f"{where}: policy_json feature_hold {k!r}: expected an integer >= 0 (frames)")
        if k and not proj:
            raise LstmFileError(f"{where}: policy_json feature_hold {k} without a feature projection "
                                f"(the hold acts on feature_proj_w's outputs)")
        self.hold = FeatureHold(k)
        rel = self.info.get("relative_joints", False)
        if not isinstance(rel, bool):
            raise LstmFileError(f"{where}: policy_json relative_joints {rel!r}: expected true or false")
        if rel and int(self.info["features"]) < int(self.info["joints"]):
            raise LstmFileError(f"{where}: policy_json relative_joints with {self.info['features']} features: "
                                f"the origin is features[0:{self.info['joints']}]")
        self.relative = rel
        head = [k for k in ("out_mean", "out_std", "out_residual") if k in arrays]
        if head and len(head) != 3:
            missing = [k for k in ("out_mean", "out_std", "out_residual") if k not in arrays]
            raise LstmFileError(f"{where}: field '{missing[0]}' missing (the output head needs all three)")
        self.head = tuple(f32(k) for k in ("out_mean", "out_std", "out_residual")) if head else None
        self.cells = []
        for l in range(self.layers):
            keys = [f"w_ih_{l}", f"w_hh_{l}", f"b_ih_{l}", f"b_hh_{l}"]
            absent = [k for k in keys if k not in arrays]
            if absent:
                raise LstmFileError(f"{where}: field '{absent[0]}' missing")
            self.cells.append(tuple(f32(k) for k in keys))
        self._check_shapes()
        self.reset()

    @classmethod
    def load(cls, path: str) -> "LstmRuntime":
        return cls(load_arrays(path), path)

    def _check_shapes(self) -> None:
        d, h, nf = self.dim, self.hidden, int(self.info["features"])
        ne = self.encoder_features
        checks = [("norm_mean", self.mean, (d,)), ("norm_std", self.std, (d,)), ("fc_w", self.fc_w, (d, h)),
                  ("fc_b", self.fc_b, (d,)), ("feature_scale", self.feature_scale, (ne,)),
                  ("feature_shift", self.feature_shift, (ne,))]
        if self.proj is not None:
            checks += [("feature_proj_w", self.proj[0], (nf, ne)), ("feature_proj_b", self.proj[1], (nf,))]
        elif ne != nf:
            raise LstmFileError(f"{self.where}: policy_json encoder_features {ne} differs from features {nf} "
                                f"without a feature projection")
        if self.head is not None:
            checks += [(k, v, (d,)) for k, v in zip(("out_mean", "out_std", "out_residual"), self.head)]
        for l, (w_ih, w_hh, b_ih, b_hh) in enumerate(self.cells):
            nin = d if l == 0 else h
            checks += [(f"w_ih_{l}", w_ih, (4 * h, nin)), (f"w_hh_{l}", w_hh, (4 * h, h)),
                       (f"b_ih_{l}", b_ih, (4 * h,)), (f"b_hh_{l}", b_hh, (4 * h,))]
        for name, arr, shape in checks:
            if arr.shape != shape:
                raise LstmFileError(f"{self.where}: '{name}' has shape {arr.shape}, expected {shape}")
            if not np.all(np.isfinite(arr)):
                raise LstmFileError(f"{self.where}: '{name}' has NaN/inf values")
        if not np.all(self.std > 0):
            raise LstmFileError(f"{self.where}: norm_std must be positive")
        if self.head is not None and not (np.all(self.head[1] > 0) and np.all(np.isin(self.head[2], (0.0, 1.0)))):
            raise LstmFileError(f"{self.where}: out_std must be positive and out_residual 0 or 1")

    def project(self, f: np.ndarray) -> np.ndarray:
        """The encoder's features -> the LSTM's (the projection where the file has one, then its
        feature_hold).  Once per step, in step order: with a hold it keeps the episode's state."""
        f = np.asarray(f, np.float32)
        if self.proj is None:
            return f
        return self.hold((self.proj[0] @ f + self.proj[1]).astype(np.float32))

    def reset(self) -> None:
        """Zero state: call between episodes."""
        self.hold.reset()
        self.h = [np.zeros(self.hidden, np.float32) for _ in range(self.layers)]
        self.c = [np.zeros(self.hidden, np.float32) for _ in range(self.layers)]

    def step_normalized(self, z: np.ndarray) -> np.ndarray:
        inp = np.asarray(z, dtype=np.float32)
        hh = self.hidden
        for l, (w_ih, w_hh, b_ih, b_hh) in enumerate(self.cells):
            gates = (w_ih @ inp + b_ih) + (w_hh @ self.h[l] + b_hh)
            i = _sigmoid(gates[0:hh])
            f = _sigmoid(gates[hh:2 * hh])
            g = np.tanh(gates[2 * hh:3 * hh])
            o = _sigmoid(gates[3 * hh:4 * hh])
            self.c[l] = (f * self.c[l] + i * g).astype(np.float32)
            self.h[l] = (o * np.tanh(self.c[l])).astype(np.float32)
            inp = self.h[l]
        return (self.fc_w @ inp + self.fc_b).astype(np.float32)

    def step(self, x: np.ndarray) -> np.ndarray:
        """Visuo-motor vector x_t (D,) in physical units -> prediction of x_{t+1} (D,)."""
        x = np.asarray(x, np.float32)
        nf, nj = int(self.info["features"]), int(self.info["joints"])
        xin = relative_rows(x, nf, nj) if self.relative else x
        y = self.step_normalized((xin - self.mean) / self.std)
        if self.head is None:
            out = (y * self.std + self.mean).astype(np.float32)
        else:
            out_mean, out_std, residual = self.head
            out = (residual * xin + y * out_std + out_mean).astype(np.float32)
        if self.relative:                      # back to joint angles: the origin of this step
            out[nf:nf + nj] += x[:nj]
        return out
