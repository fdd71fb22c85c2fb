"""The least total pull among the commands that keep every cable taut (``least_taut_pull``) on the
two-segment, six-cable model whose cables go slack."""

from __future__ import annotations

import numpy as np
import pytest

from tendonlab.control import make_controller
from tendonlab.control.learned.config import TrainConfig
from tendonlab.errors import SpecError
from tendonlab.kinematics import PiecewiseConstantCurvature
from tendonlab.kinematics.redundancy import feasible_alternatives, least_pull, least_taut_pull, taut_margins, total_pull

TWO = PiecewiseConstantCurvature()


def _commands(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.0, 10.0, (n, 6))
    d[np.arange(n), rng.integers(0, 6, n)] = 0.0
    return d


def test_taut_margins_are_exactly_where_no_cable_is_slack():
    d = _commands(0, 2000)
    margins = taut_margins(d, 3)
    assert margins.shape == (2000, 2)
    assert np.array_equal((margins >= 0.0).all(axis=1), TWO.slack(d).max(axis=1) == 0.0)
    assert 0.3 < (margins[:, 1] < 0.0).mean() < 0.7  # about half of these commands leave a cable slack
    with pytest.raises(ValueError, match="cables_per_segment must divide the 6 cables, got 4"):
        taut_margins(d, 4)


def test_taut_commands_reach_the_target_with_every_cable_taut():
    targets = TWO.forward(_commands(1, 12))
    found = least_taut_pull(TWO, targets, on_miss="project")
    reached = found.error <= 1e-3
    assert reached.sum() >= 10  # a target of a random command need not have a taut command (measured: 12 of 12)
    assert np.linalg.norm(TWO.forward(found.solution[reached]) - targets[reached], axis=1).max() < 1e-6
    assert TWO.slack(found.solution[reached]).max() == 0.0
    # With a margin every segment stays compressed by at least that much.
    held = least_taut_pull(TWO, targets[reached][:4], margin=0.5)
    assert taut_margins(held.solution, 3).min() >= 0.5 - 1e-9 and held.error.max() < 1e-6
    assert (total_pull(held.solution) >= total_pull(found.solution[reached][:4]) - 1e-6).all()


def test_the_taut_least_pulls_no_more_than_random_taut_commands_and_agrees_with_least_pull_where_that_is_taut():
    targets = TWO.forward(_commands(2, 12))
    taut = least_taut_pull(TWO, targets, on_miss="project")
    ok = taut.error <= 1e-3
    alternatives, reached = feasible_alternatives(TWO, targets, 3, count=12)
    reached &= (TWO.slack(alternatives.reshape(-1, 6)).max(axis=1) == 0.0).reshape(reached.shape)
    reached &= ok[:, None]
    assert reached.sum() > 20
    assert (alternatives.sum(axis=2)[reached] >= np.repeat(total_pull(taut.solution)[:, None], 12, axis=1)[reached] - 1e-6).all()
    free = least_pull(TWO, targets, on_miss="project")
    already = (TWO.slack(free.solution).max(axis=1) == 0.0) & (free.error <= 1e-3) & ok
    assert 2 <= already.sum() < 12  # some least-pull commands are taut, some are not
    gap = total_pull(taut.solution) - total_pull(free.solution)
    # Where the least pull is taut already the two agree: the same pull (median), never more; the
    # least-pull search, local, stops up to 0.008 mm of pull above the taut one on 2 of these 6.
    assert np.median(np.abs(gap[already])) < 1e-6 and gap[already].max() < 1e-6 and gap[already].min() > -0.02
    # Elsewhere keeping the cables taut costs pull, mostly: both searches are local, and on one of
    # these six targets the taut search finds 3.3 mm less than the least-pull one.
    assert np.median(gap[ok & ~already]) > 0.1


def test_the_taut_objective_through_inverse_the_controller_spec_and_the_training_config():
    target = TWO.forward([[0.0, 6.0, 6.0, 0.0, 0.0, 0.0]])  # segment 2 slack in the command it came from
    d = TWO.inverse(target, taut=0.0)
    assert TWO.slack(d).max() == 0.0 and np.linalg.norm(TWO.forward(d) - target) < 1e-6
    with pytest.raises(ValueError, match="give one secondary objective, not both"):
        TWO.inverse(target, taut=0.0, direction=[0.0, 0.0, 1.0])
    controller = make_controller("pcc?taut=0.2", robot=None)
    assert controller.inverse_options == {"taut": 0.2}
    inside = TWO.forward([[1.0, 4.0, 2.0, 5.0, 6.0, 4.0]])  # margins 2.3 and 2.7 mm
    assert taut_margins(controller.predict(inside), 3).min() >= 0.2 - 1e-9
    with pytest.raises(SpecError, match="taut"):
        make_controller("pcc?taut=-1")
    with pytest.raises(ValueError, match="margin must be finite mm >= 0, got -1"):
        least_taut_pull(TWO, target, margin=-1.0)
    assert TrainConfig(objective="least-taut-pull").cables_per_segment == 3
    with pytest.raises(ValueError, match="cables_per_segment must be an integer >= 1, got 0"):
        TrainConfig(objective="least-taut-pull", cables_per_segment=0)
