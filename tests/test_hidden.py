"""The hidden process: change frequency, autocorrelation, bounds, fixed tasks, presets."""

import numpy as np
import pytest

from nsrl.envs.hidden import (
    DYNAMICS_PRESETS,
    UNCERTAINTY_PRESETS,
    HiddenParam,
    HiddenProcess,
    parse_hidden_spec,
    resolve_autocorrelation,
    resolve_change_prob,
)
from nsrl.errors import UsageError


def run_process(change_prob, rho, steps, sigma=None, seed=0):
    p = HiddenProcess([HiddenParam("x", -10.0, 10.0)], change_prob, rho, sigma=sigma)
    rng = np.random.default_rng(seed)
    values, changes = [p.reset(rng)[0]], []
    for _ in range(steps):
        changes.append(p.step(rng))
        values.append(p.value[0])
    return np.array(values), np.array(changes)


@pytest.mark.parametrize("change_prob", [0.02, 0.1, 0.5])
def test_change_frequency_matches_change_prob(change_prob):
    _, changes = run_process(change_prob, 0.5, 20_000)
    assert changes.mean() == pytest.approx(change_prob, abs=4 * np.sqrt(change_prob / 20_000) + 1e-3)


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9])
def test_lag1_autocorrelation_of_jumps_matches_rho(rho):
    # sigma small against the bounds, so clipping is rare and the AR(1) estimate is clean.
    values, changes = run_process(1.0, rho, 20_000, sigma=[1.0])
    x = values[1:][changes] - 0.0  # mu = 0
    r1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert r1 == pytest.approx(rho, abs=0.04)
    assert x.std() == pytest.approx(1.0, rel=0.08)  # stationary std is sigma


def test_values_stay_in_bounds_and_change_prob_zero_is_fixed():
    values, _ = run_process(1.0, 0.0, 5000)  # sigma = range/4: clipping happens
    assert values.min() >= -10.0 and values.max() <= 10.0
    values, changes = run_process(0.0, 0.0, 1000)
    assert not changes.any() and np.all(values == values[0])


def test_fixed_task_never_moves_and_is_validated():
    p = HiddenProcess([HiddenParam("a", 0, 1), HiddenParam("b", 0, 1)], 1.0, 0.0)
    p.fix([0.25, 0.75])
    rng = np.random.default_rng(0)
    assert p.reset(rng).tolist() == [0.25, 0.75]
    for _ in range(100):
        assert not p.step(rng)
    assert p.value.tolist() == [0.25, 0.75]
    with pytest.raises(UsageError, match="outside"):
        p.fix([2.0, 0.5])
    with pytest.raises(UsageError, match="needs 2 values"):
        p.fix([0.5])


def test_initial_value_depends_on_seed():
    firsts = {run_process(0.0, 0.0, 0, seed=s)[0][0] for s in range(5)}
    assert len(firsts) == 5


def test_presets_and_numbers_resolve():
    assert resolve_change_prob("high") == DYNAMICS_PRESETS["high"]
    assert resolve_autocorrelation("low") == UNCERTAINTY_PRESETS["low"]
    assert resolve_change_prob("0.3") == 0.3 and resolve_autocorrelation(0.7) == 0.7
    assert UNCERTAINTY_PRESETS["high"] < UNCERTAINTY_PRESETS["mid"] < UNCERTAINTY_PRESETS["low"]
    for bad in ["sometimes", "1.5", "-0.1"]:
        with pytest.raises(UsageError):
            resolve_change_prob(bad)


@pytest.mark.parametrize("spec", ["m", "m=1", "m=a:b", "=1:2", "m=2:1", "m=1:1", "m=1:inf"])
def test_bad_hidden_specs_are_rejected(spec):
    with pytest.raises(UsageError):
        parse_hidden_spec(spec)


def test_good_hidden_spec():
    assert parse_hidden_spec("g=8:12") == HiddenParam("g", 8.0, 12.0)
