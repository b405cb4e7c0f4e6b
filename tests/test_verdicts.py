"""The paper suite's verdicts check the whole claim: every feasible point of a trend, every pair of an order."""
from splitinfer.bench.paper.verdicts import order, ranking, trend


def test_a_curve_that_rises_in_the_middle_does_not_agree_with_more_x_less_y():
    # end points fall (4.9 -> 4.5) but the curve rises from 4.56 to 5.01 between them
    assert trend([4.9, 4.56, 5.01, 4.7, 4.5]) == "no"


def test_a_curve_that_never_rises_agrees():
    assert trend([5.0, 4.8, 4.8, 4.2]) == "yes"
    assert trend([4.0, 4.0, 4.0]) == "no"  # flat: "less" does not hold


def test_only_feasible_points_count():
    # the rising point is infeasible: the code marks it so, and it describes no runnable plan
    assert trend([5.0, 6.0, 4.0], feasible=[True, False, True]) == "yes"
    # an infeasible end point cannot make a flat feasible curve fall
    assert trend([5.0, 5.0, 1.0], feasible=[True, True, False]) == "no"
    assert trend([5.0, 1.0], feasible=[True, False]) == "n/a"


def test_rising_claims():
    assert trend([0.1, 0.5, 1.0], falling=False) == "yes"
    assert trend([0.1, 0.6, 0.5, 1.0], falling=False) == "no"


def test_an_order_with_one_pair_swapped_does_not_agree():
    stated = ["ppo", "static", "greedy", "random"]
    # ppo lowest and random highest, but greedy before static: the stated order fails
    assert order({"ppo": 1.50, "static": 1.649, "greedy": 1.598, "random": 5.0}, stated) == "no"
    assert order({"ppo": 1.50, "static": 1.55, "greedy": 1.598, "random": 5.0}, stated) == "yes"
    assert order({"ppo": 1.50, "static": None, "greedy": 1.598, "random": 5.0}, stated) == "n/a"
    assert ranking({"ppo": 1.5, "greedy": 1.598, "static": 1.649}) == "ppo < greedy < static"
