"""The policy loop: frame -> preprocess -> encoder -> LSTM step -> joint angles and gripper,
timed per stage (the paper's Table II).  Written once: a deployed folder runs it as is, and the PC's
Policy (pbdcae_gen/runtime/policy.py) wraps it with its checks, step limit and gripper rule.
numpy only."""
from __future__ import annotations

import time

import numpy as np

from golden import Bundle, LstmRuntime, features

from .blas import small_products, step_context
from .preprocess import Resizer

STAGES = ("preprocess", "encoder", "lstm")


def lstm_matrices(lstm: LstmRuntime) -> list[np.ndarray]:
    """The weight matrices one LSTM step multiplies by."""
    mats = [w for cell in lstm.cells for w in cell[:2]] + [lstm.fc_w]
    return mats + ([lstm.proj[0]] if lstm.proj is not None else [])


class BoardPolicy:
    """preprocess: camera frame -> the encoder's input; encode: that input -> float32 features."""

    def __init__(self, lstm: LstmRuntime, encode, preprocess):
        self.lstm, self.encode, self.preprocess = lstm, encode, preprocess
        self.nf = int(lstm.info["features"])
        self.joints = int(lstm.info["joints"])
        self.seconds = {s: [] for s in STAGES}
        self.last_input = None           # the LSTM's input of the last step (the visited state, for DAgger)
        self.one_blas_thread = small_products(lstm_matrices(lstm))    # pbdcae_board/blas.py: why

    @classmethod
    def for_bundle(cls, bundle: Bundle, lstm: LstmRuntime, integers_fn) -> "BoardPolicy":
        """The board's loop: its own resize, any frame -> feature integers backend, the host affine."""
        h, w, _ = bundle.input_shape
        return cls(lstm, lambda x: features(bundle, np.asarray(integers_fn(x))), Resizer(h, w).to_input)

    def reset(self) -> None:
        self.lstm.reset()

    def step(self, frame: np.ndarray, joints: np.ndarray, gripper: float) -> tuple[np.ndarray, float]:
        t0 = time.perf_counter()
        x_in = self.preprocess(frame)
        t1 = time.perf_counter()
        f = self.lstm.project(self.encode(x_in))        # identity unless the policy projects its features
        t2 = time.perf_counter()
        x = np.concatenate([np.asarray(f, np.float32), np.asarray(joints, np.float32).reshape(-1),
                            np.float32([gripper])])
        self.last_input = x
        with step_context(self.one_blas_thread):
            y = self.lstm.step(x)
        t3 = time.perf_counter()
        for s, dt in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2)):
            self.seconds[s].append(dt)
        return y[self.nf:self.nf + self.joints].copy(), float(y[self.nf + self.joints])

    def totals(self) -> dict:
        """Seconds per stage summed over the steps run, and the step count."""
        return {**{s: float(sum(v)) for s, v in self.seconds.items()}, "steps": len(self.seconds["lstm"])}

    def table(self) -> list[str]:
        """Mean milliseconds per stage over the steps run, as the paper's Table II."""
        n = len(self.seconds["lstm"])
        if n == 0:
            return ["no steps run"]
        ms = {s: 1e3 * float(np.mean(v)) for s, v in self.seconds.items()}
        total = sum(ms.values())
        lines = [f"{'stage':12} {'ms per step':>12}   ({n} steps, measured on this machine)"]
        lines += [f"{s:12} {ms[s]:>12.3f}" for s in STAGES]
        lines.append(f"{'total':12} {total:>12.3f}")
        lines.append(f"{'fps':12} {1e3 / total:>12.1f}")
        return lines
