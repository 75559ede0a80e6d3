"""BN + sign -> integer threshold, checked against the float64 decision for every accumulator value."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pbdcae_gen.hls.plan import popcount_threshold
from pbdcae_gen.vision.threshold import fold_bn_sign

finite = st.floats(-1e3, 1e3, allow_nan=False, width=32)


def bn_decision(a, mean, var, gamma, beta, eps):
    return gamma * (a - mean) / np.sqrt(var + eps) + beta >= 0


@settings(max_examples=300, deadline=None)
@given(mean=finite, var=st.floats(0, 1e4, width=32), gamma=st.one_of(finite, st.just(0.0)),
       beta=st.one_of(finite, st.floats(-1e7, 1e7, width=32)), acc_max=st.integers(1, 3000))
def test_threshold_reproduces_bn_sign_for_every_accumulator(mean, var, gamma, beta, acc_max):
    eps = 1e-5
    t, flip = fold_bn_sign([mean], [var], [gamma], [beta], eps, acc_max)
    a = np.arange(-acc_max, acc_max + 1, dtype=np.float64)
    want = bn_decision(a, mean, var, gamma, beta, eps)
    got = np.where(flip[0], -a, a) >= t[0]
    y = gamma * (a - mean) / np.sqrt(var + eps) + beta
    near_tie = np.abs(y) < 1e-9 * max(1.0, abs(beta), abs(gamma) * acc_max)
    assert np.array_equal(got[~near_tie], want[~near_tie])
    assert -acc_max <= t[0] <= acc_max + 1          # fits the accumulator width


def test_edge_cases_gamma_sign_zero_and_saturation():
    acc_max = 10
    t, flip = fold_bn_sign([0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1], [1, -1, 0, 0, 1, 1], [0.5, 0.5, 0.1, -0.1, 1e6, -1e6],
                           0.0, acc_max)
    assert list(flip) == [False, True, False, False, False, False]
    assert t[0] == 0 and t[1] == 0                    # a >= -0.5 ; -a >= -floor(0.5)
    assert t[2] == -acc_max and t[3] == acc_max + 1   # constant +1 / constant -1
    assert t[4] == -acc_max and t[5] == acc_max + 1   # beta saturates the channel


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 5000), data=st.data())
def test_popcount_domain_is_equivalent(n, data):
    t = data.draw(st.integers(-n, n + 1))
    pc = np.arange(0, n + 1)
    tpc = popcount_threshold(t, n)
    assert np.array_equal(2 * pc - n >= t, pc >= tpc)
    assert 0 <= tpc <= n + 1
