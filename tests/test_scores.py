"""A CEM sample's score from its K episodes (es_impedance/learn/scores.py): the rules
against a direct computation, train's CEM update under each rule against a CEM told the
independently computed scores, the run.json record and the CLI."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from es_impedance.envs.block2d import Block2DInsertion
from es_impedance.envs.rollout import prepare_population, rollout_starts
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import CEM, CEMConfig, make_policy, train
from es_impedance.learn.scores import StartScore
from es_impedance.learn.train import iteration_starts

# the three named starts, short episodes, a loose distance criterion: successes vary
TASK = {"start": "default,upper_left,right", "horizon": 60, "success_criterion": "distance", "success_distance": 0.3}


def test_rules_by_hand():
    env = Block2DInsertion(**TASK)
    pi = make_policy("block2d", 0)
    res = rollout_starts(env, prepare_population(pi, np.tile(pi.get_params(), (2, 1)), 2, "block2d"), env.nominal_starts())
    res = dataclasses.replace(res, returns=np.array([-1.0, -5.0, -3.0, -2.0, -2.5, -2.0]),
                              success=np.array([True, False, True, False, False, False]))
    assert np.array_equal(StartScore()(res, 3), [-3.0, -6.5 / 3])
    assert np.array_equal(StartScore("worst")(res, 3), [-5.0, -2.5])
    assert np.array_equal(StartScore("worst", 10.0)(res, 3), [-5.0, -2.5])    # a start without success decides
    assert np.array_equal(StartScore("mean", 3.0)(res, 3), [-1.0, -6.5 / 3])
    # successes: 10 per successful start + the worst return (not the worst of return + bonus)
    assert np.array_equal(StartScore("successes", 10.0)(res, 3), [20.0 - 5.0, -2.5])
    assert np.array_equal(StartScore("successes")(res, 3), [-5.0, -2.5])
    assert StartScore().is_mean_return and not StartScore("worst").is_mean_return


@pytest.mark.parametrize("rule, bonus", [("mean", 0.0), ("worst", 0.0), ("worst", 500.0), ("mean", 3000.0),
                                         ("successes", 500.0)])
def test_train_updates_the_cem_from_the_chosen_score(rule, bonus):
    res = train(None, "block2d", seed=3, iterations=1, starts=3, task_kwargs=TASK, start_score=rule, success_bonus=bonus,
                cem=CEMConfig(init_std=0.5, iterations=1))
    env = Block2DInsertion(**TASK)
    starts = iteration_starts(env, 3, 0, 3)
    pi = make_policy("block2d", 3)
    algo = CEM(pi.get_params(), CEMConfig(init_std=0.5, iterations=1), np.random.default_rng(np.random.SeedSequence([3, 0xCE])))
    thetas, _, _ = algo.ask(lambda th: env.initial_action_within_limits(pi, th, starts=starts))
    separate = [env.rollout_population(pi, thetas, start=tuple(s)) for s in starts]
    S = np.stack([r.success for r in separate], axis=1)
    R = np.stack([r.returns for r in separate], axis=1) + bonus * S
    scores = R.mean(axis=1) if rule == "mean" else R.min(axis=1)
    if rule == "successes":
        scores = bonus * S.sum(axis=1) + (R - bonus * S).min(axis=1)
    means = np.stack([r.returns for r in separate], axis=1).mean(axis=1)
    assert res.rows[0]["mean_return"] == pytest.approx(means.mean(), rel=1e-12)   # the log keeps returns
    if bonus:
        assert 0 < np.stack([r.success for r in separate]).sum() < R.size            # the bonus ranks
    # the scores rank the samples differently from the mean return: a rule that is ignored fails
    if (rule, bonus) != ("mean", 0.0):
        assert set(np.argsort(scores)[-3:]) != set(np.argsort(means)[-3:])
    algo.tell(thetas, scores)
    np.testing.assert_allclose(res.final_params, algo.mean, rtol=0, atol=1e-12)
    assert res.best_return == pytest.approx(scores.max(), rel=1e-12)


def test_bad_scores_are_refused():
    for kwargs, message in (({"rule": "median"}, "start_score"), ({"success_bonus": -1.0}, "success_bonus"),
                            ({"success_bonus": float("nan")}, "success_bonus"), ({"success_bonus": True}, "success_bonus")):
        with pytest.raises(InvalidInputError, match=message):
            StartScore(**kwargs)
    with pytest.raises(InvalidInputError, match="start_score"):
        train(None, "block2d", iterations=1, start_score="best")


SMALL = ["--iterations", "1", "--num-samples", "3", "--num-elites", "2", "--quiet", "--validation", "0"]


def test_cli_records_the_score_and_refuses_it_with_paper(tmp_path, capsys):
    from es_impedance.cli import main

    out = tmp_path / "worst"
    assert main(["train", "block2d", "--start", "default,right", "--start-noise", "0", "--start-score", "worst",
                 "--success-bonus", "1000", "--out", str(out), *SMALL]) == 0
    cfg = json.loads((out / "run.json").read_text())["config"]
    assert cfg["start_score"] == "worst" and cfg["success_bonus"] == 1000.0
    # resuming with another score is refused, naming the setting
    assert main(["train", "block2d", "--start", "default,right", "--start-noise", "0", "--out", str(out), *SMALL,
                 "--iterations", "2"]) == 2
    assert "start_score" in capsys.readouterr().err
    bad = tmp_path / "paper"
    assert main(["train", "block2d", "--paper", "--success-bonus", "5", "--out", str(bad), *SMALL]) == 2
    assert "--paper" in capsys.readouterr().err and not (bad / "run.json").exists()
