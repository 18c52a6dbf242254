"""PIDLagrangian: the λ sequence for a scripted cost sequence, computed by hand.

Gains Kp = 1, Ki = .5, Kd = 2, delay 2, both smoothings .5, D = 10, I₀ = .1:

=====  ====  =====  =====  ===========  =====================  ========================
step   J_c   e      I      P            C (smoothed cost)      λ = Kp P + I + Kd max(0, C − C₋₂)
=====  ====  =====  =====  ===========  =====================  ========================
1      14    4      2.1    2            7                      2 + 2.1 + 2·(7 − 0) = 18.1
2      18    8      6.1    5            12.5                   5 + 6.1 + 2·(12.5 − 0) = 36.1
3      6     −4     4.1    .5           9.25                   .5 + 4.1 + 2·(9.25 − 7) = 9.1
4      10    0      4.1    .25          9.625                  .25 + 4.1 + 0 (C fell) = 4.35
5      0     −10    0      −4.875       4.8125                 max(0, −4.875 + 0) = 0
=====  ====  =====  =====  ===========  =====================  ========================

(I is clamped at 0 at step 5: 4.1 − 5 < 0.)
"""

import pytest
import torch

from coxq_torchrl.objectives import PIDLagrangian

COSTS = [14.0, 18.0, 6.0, 10.0, 0.0]
LAMBDAS = [18.1, 36.1, 9.1, 4.35, 0.0]
GAINS = dict(kp=1.0, ki=0.5, kd=2.0, d_delay=2, p_ema=0.5, d_ema=0.5, lambda_init=0.1)


def test_lambda_sequence_by_hand():
    pid = PIDLagrangian(10.0, **GAINS)
    assert pid.multiplier == 0.0  # λ starts at 0; lambda_init seeds the integral term
    got = [pid.update(c) for c in COSTS]
    assert got == pytest.approx(LAMBDAS, abs=1e-12)
    assert float(pid.integral) == 0.0


def test_integral_only_controller_is_a_projected_gradient_ascent():
    # Kp = Kd = 0: λ_k = max(0, λ_{k−1} + Ki (J_c − D)), the plain Lagrangian update
    pid = PIDLagrangian(5.0, kp=0.0, ki=0.1, kd=0.0, lambda_init=0.0)
    got = [pid.update(c) for c in (15.0, 15.0, 0.0, 0.0, 0.0)]
    assert got == pytest.approx([1.0, 2.0, 1.5, 1.0, 0.5])


def test_diff_norm_clamps_to_one_and_none_to_lambda_max():
    diff = PIDLagrangian(10.0, **{**GAINS, "norm": "diff"})
    # step 1: I = min(1, 2.1) = 1, λ = min(1, 2 + 1 + 14) = 1
    assert diff.update(14.0) == 1.0 and float(diff.integral) == 1.0
    capped = PIDLagrangian(10.0, **{**GAINS, "norm": "none", "lambda_max": 20.0})
    assert [capped.update(c) for c in COSTS[:3]] == pytest.approx([18.1, 20.0, 9.1])
    free = PIDLagrangian(10.0, **{**GAINS, "norm": "sum", "lambda_max": 20.0})
    assert free.update(14.0) == pytest.approx(18.1) and free.update(18.0) == pytest.approx(36.1)


def test_combined_advantage_per_norm():
    a_r, a_c = torch.tensor([1.0, -2.0]), torch.tensor([0.5, 1.0])
    for norm, expected in [
        ("sum", [(1 - 3 * 0.5) / 4, (-2 - 3) / 4]),  # (A_r − λ A_c) / (1 + λ), λ = 3
        ("none", [1 - 1.5, -2 - 3]),
    ]:
        pid = PIDLagrangian(0.0, kp=0.0, ki=1.0, kd=0.0, lambda_init=0.0, norm=norm)
        pid.update(3.0)  # I = 3, λ = 3
        torch.testing.assert_close(pid.combine(a_r, a_c), torch.tensor(expected))
    pid = PIDLagrangian(0.0, kp=0.0, ki=1.0, kd=0.0, lambda_init=0.0, norm="diff")
    pid.update(0.25)  # λ = .25: (1 − λ) A_r − λ A_c
    torch.testing.assert_close(pid.combine(a_r, a_c), torch.tensor([0.75 - 0.125, -1.5 - 0.25]))


def test_state_dict_resumes_the_sequence_exactly():
    pid = PIDLagrangian(10.0, **GAINS)
    for c in COSTS[:3]:
        pid.update(c)
    other = PIDLagrangian(10.0, **GAINS)
    other.load_state_dict(pid.state_dict())
    assert other.multiplier == pytest.approx(9.1)
    assert [other.update(c) for c in COSTS[3:]] == pytest.approx(LAMBDAS[3:], abs=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"kp": -0.1}, "kp"),
        ({"ki": float("nan")}, "ki"),
        ({"d_delay": 0}, "d_delay"),
        ({"p_ema": 1.0}, "p_ema"),
        ({"d_ema": -0.5}, "d_ema"),
        ({"norm": "max"}, "norm"),
        ({"lambda_init": -1.0}, "lambda_init"),
        ({"lambda_max": 0.0}, "lambda_max"),
    ],
)
def test_constructor_errors_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        PIDLagrangian(10.0, **kwargs)


def test_bad_cost_is_an_error():
    with pytest.raises(ValueError, match="episode_cost_limit"):
        PIDLagrangian(-1.0)
    with pytest.raises(ValueError, match="episode_cost must be a finite number, got nan"):
        PIDLagrangian(1.0).update(float("nan"))
