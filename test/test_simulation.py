"""A small seeded Monte Carlo reproduces the paper's findings (III.E, IV.C)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper

from poe_calibration.core.planning.simulate import Setup, monte_carlo, run_trial


@pytest.mark.parametrize("robot", ["6dof", "scara"])
def test_constrained_wins_on_strict_and_free_wins_on_relax(robot: str) -> None:
    nominal = paper(robot, "nominal")
    med: dict[str, dict[str, float]] = {}
    for variant in ("strict", "relax"):
        study = monte_carlo(Setup(nominal, paper(robot, variant), verification_poses=200),
                            trials=12, seed=3, workers=2)
        med[variant] = {k: float(np.median(v)) for k, v in study.max_error.items()}
    strict, relax = med["strict"], med["relax"]
    # calibration takes the error from tens of millimetres to tens of micrometres
    assert strict["nominal"] > 10 and relax["nominal"] > 10
    assert 0.005 < strict["free"] < 0.04
    assert strict["constrained"] < strict["free"]
    assert relax["free"] < relax["constrained"]
    # the free method does not care whether the relations hold
    assert relax["free"] == pytest.approx(strict["free"], rel=0.3)
    # the paper's surprise: projection is the worst on the 6-DoF robot
    if robot == "6dof":
        assert strict["projection"] > strict["constrained"]
        assert relax["projection"] > relax["free"]


def test_trials_do_not_depend_on_the_process_split() -> None:
    setup = Setup(paper("scara", "nominal"), paper("scara", "strict"), methods=("free",),
                  calibration_poses=40, verification_poses=50)
    one = monte_carlo(setup, trials=4, seed=9, workers=1)
    two = monte_carlo(setup, trials=4, seed=9, workers=2)
    np.testing.assert_array_equal(one.max_error["free"], two.max_error["free"])
    np.testing.assert_array_equal(run_trial(setup, 9, 2)[:, 0],
                                  [one.max_error["nominal"][2], one.max_error["free"][2]])
