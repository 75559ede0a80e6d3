"""The gripper rule of issue 16 on hand-made command sequences, and its place in the Policy."""
from __future__ import annotations

import numpy as np
import pytest

from pbdcae_gen.common.errors import PbdcaeError
from pbdcae_gen.robot import NUM_JOINTS
import torch

from pbdcae_gen.motion.losses import BinaryGripper, paper_losses
from pbdcae_gen.lstm.model import MotionLSTM
from pbdcae_gen.runtime.gripper import RULES, GripperLatch, make_rule
from pbdcae_gen.runtime.policy import Policy


def run(latch, commands):
    return [latch(c) for c in commands]


def test_flicker_around_one_half_does_not_close():
    assert run(GripperLatch(), [0.49, 0.52, 0.47, 0.55, 0.5, 0.6, 0.45]) == [0.0] * 7


def test_closes_after_the_command_holds_high_and_opens_after_it_holds_low():
    seq = [0.2, 0.7, 0.5, 0.7, 0.8, 0.9, 0.5, 0.3, 0.5, 0.3, 0.2, 0.1]
    assert run(GripperLatch(), seq) == [0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 0, 0]
    one = GripperLatch(hold=1)
    assert run(one, [0.64, 0.65, 0.36, 0.35]) == [0, 1, 1, 0]


def test_the_threshold_rule_is_open_or_closed_at_one_half():
    rule = make_rule("threshold")
    assert rule.name == "threshold" and make_rule("raw") is None and make_rule("hysteresis").name == "hysteresis"
    assert run(rule, [0.2, 0.5, 0.49999, 0.7, 0.3, 0.5]) == [0, 1, 0, 1, 0, 1]
    with pytest.raises(PbdcaeError, match="gripper_rule 'latch'"):
        make_rule("latch")
    assert RULES == ("raw", "hysteresis", "threshold")


def test_binary_gripper_feeds_back_open_or_closed_with_a_straight_through_gradient():
    b = BinaryGripper.of(2, mean=0.4, std=0.5)          # raw 0.5 -> 0.2, 0 -> -0.8, 1 -> 1.2 normalized
    assert (b.threshold, b.open, b.closed) == pytest.approx((0.2, -0.8, 1.2))
    y = torch.tensor([[0.5, -1.0, 0.3], [0.5, -1.0, 0.1], [0.0, 0.0, 0.2]], requires_grad=True)
    out = b.feed_back(y)
    assert out[:, 2].tolist() == pytest.approx([1.2, -0.8, 1.2])
    assert torch.equal(out[:, :2], y[:, :2])
    out[:, 2].sum().backward()
    assert y.grad[:, 2].tolist() == [1.0, 1.0, 1.0] and y.grad[:, :2].abs().sum() == 0
    # in the losses: only the multi-step recursion changes (the single-step pass is teacher forced)
    torch.manual_seed(0)
    model, x, mask = MotionLSTM(3, 6, 1), torch.randn(2, 8, 3), torch.ones(2, 8)
    a, c = paper_losses(model, x, mask), paper_losses(model, x, mask, binary_gripper=BinaryGripper(2, 0.0, -1.0, 1.0))
    assert torch.equal(a.single, c.single) and not torch.equal(a.multi, c.multi)


def test_reset_and_bad_parameters():
    latch = GripperLatch(hold=1)
    latch(0.9)
    latch.reset()
    assert latch(0.5) == 0.0
    latch.reset(closed=True)
    assert latch(0.5) == 1.0
    for kw in ({"close_at": 0.4, "open_at": 0.5}, {"hold": 0}, {"close_at": 1.5}):
        with pytest.raises(PbdcaeError):
            GripperLatch(**kw)
    with pytest.raises(PbdcaeError, match="not a finite"):
        GripperLatch()(float("nan"))


class _ScriptedLstm:
    """An LSTM stand-in whose gripper output follows a script."""

    def __init__(self, grips, nf=4):
        self.info = {"features": nf, "joints": NUM_JOINTS}     # as host/policy.json has them
        self.grips, self.t, self.nf = list(grips), 0, nf
        # the matrices the loop sizes its BLAS threads by (pbdcae_board/loop.lstm_matrices): none here
        self.cells, self.fc_w, self.proj = [], np.zeros((NUM_JOINTS + 1, nf), np.float32), None

    def reset(self):
        self.t = 0

    def project(self, f):          # golden/lstm.py LstmRuntime.project without a projection
        return np.asarray(f, np.float32)

    def step(self, x):
        y = np.zeros(self.nf + NUM_JOINTS + 1, np.float32)
        y[self.nf + NUM_JOINTS] = self.grips[self.t]
        self.t += 1
        return y


def test_policy_applies_the_rule_only_when_asked():
    grips = [0.2, 0.7, 0.7, 0.52, 0.3, 0.3]
    frame = np.zeros((8, 8, 3), np.uint8)
    pol = Policy(_ScriptedLstm(grips), lambda x: np.zeros(4, np.float32), (8, 8))
    raw = [pol.step(frame, np.zeros(NUM_JOINTS), 0.0)[1] for _ in grips]
    assert np.allclose(raw, grips)
    pol.gripper_rule = GripperLatch()
    pol.reset()
    latched = [pol.step(frame, np.zeros(NUM_JOINTS), 0.0)[1] for _ in grips]
    assert latched == [0.0, 0.0, 1.0, 1.0, 1.0, 0.0]


def test_the_chunk_head_scores_the_next_k_motor_vectors_of_each_step():
    """losses.ChunkHead against a plain loop: the state after x_t predicts the motor part of
    x_{t+1} .. x_{t+K}; steps past an episode's end (mask 0, or past T) do not count."""
    from pbdcae_gen.motion.losses import ChunkHead
    torch.manual_seed(3)
    b, t, feats, motor, k, hid = 2, 7, 2, 3, 4, 5
    head = ChunkHead(hid, k, feats, motor)
    h, x = torch.randn(b, t - 1, hid), torch.randn(b, t, feats + motor)
    mask = torch.ones(b, t)
    mask[1, 5:] = 0                                   # the second episode has 5 steps
    pred = head.fc(h).view(b, t - 1, k, motor).detach()
    sq, n = 0.0, 0
    for bi in range(b):
        for ti in range(t - 1):
            for ki in range(k):
                j = ti + 1 + ki
                if j < t and mask[bi, j] > 0:
                    sq += float(((pred[bi, ti, ki] - x[bi, j, feats:]) ** 2).mean())
                    n += 1
    assert float(head.loss(h, x, mask).detach()) == pytest.approx(sq / n, rel=1e-6)
    # in the losses: it adds chunk_weight * Lc and leaves Lm, Ls, Lh as they are
    model, xx, mm = MotionLSTM(feats + motor, hid, 2), torch.randn(2, 8, feats + motor), torch.ones(2, 8)
    a = paper_losses(model, xx, mm)
    c = paper_losses(model, xx, mm, chunk=head, chunk_weight=0.5)
    assert a.chunk is None and torch.equal(a.multi, c.multi) and torch.equal(a.single, c.single)
    assert float(c.total) == pytest.approx(float(a.total) + 0.5 * float(c.chunk), rel=1e-6)
