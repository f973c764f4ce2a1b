"""ICPResult: summary, JSON, immutability, stop_if_empty and progress output."""

from __future__ import annotations

import json

import numpy as np
import pytest

import icp_rl
from icp_rl.demo import example_data


@pytest.fixture(scope="module")
def result():
    X, y, env = example_data(500, seed=0)
    return icp_rl.icp(X, y, env)


def test_summary_lists_every_variable_and_the_estimate(result):
    text = result.summary()
    for name in result.feature_names:
        assert name in text
    assert "estimated causal predictors: X1, X2" in text


def test_to_dict_round_trips_through_json(result):
    d = json.loads(json.dumps(result.to_dict()))
    assert d["causal_names"] == ["X1", "X2"]
    assert len(d["set_pvalues"]) == 32
    assert d["conf_int"]["X1"][0] == pytest.approx(result.conf_int[0, 0])
    assert d["accepted_sets"] == [sorted(s) for s in result.accepted_sets]


def test_result_is_immutable(result):
    with pytest.raises(AttributeError):
        result.alpha = 0.1
    with pytest.raises(ValueError):
        result.pvalues[0] = 0.5
    with pytest.raises(ValueError):
        result.conf_int[0, 0] = 0.0


def test_stop_if_empty_stops_once_the_estimate_is_empty():
    rng = np.random.default_rng(0)
    env = np.repeat([0, 1, 2], 200)
    X = rng.normal(size=(600, 8))
    y = rng.normal(size=600)  # nothing causes y: the empty set is accepted first
    full = icp_rl.icp(X, y, env)
    early = icp_rl.icp(X, y, env, stop_if_empty=True)
    assert early.causal_set == full.causal_set == frozenset()
    assert early.n_sets_tested < full.n_sets_tested
    assert not early.complete and full.complete
    assert any("stop_if_empty" in note for note in early.notes)


def test_stop_if_empty_finds_the_same_estimate():
    from icp_rl.demo import example_data

    for seed in range(5):
        X, y, env = example_data(300, seed=seed)
        full = icp_rl.icp(X, y, env)
        fast = icp_rl.icp(X, y, env, stop_if_empty=True)
        assert fast.causal_set == full.causal_set
        assert fast.n_sets_tested <= full.n_sets_tested


def test_progress_bar_goes_to_stderr_and_can_be_silenced(capsys, monkeypatch):
    import io
    import sys

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    X, y, env = example_data(50, seed=1)
    icp_rl.icp(X, y, env, progress=True)
    assert capsys.readouterr().err == ""  # not a terminal (a log, a capture): no bar
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    icp_rl.icp(X, y, env, progress=True)
    assert "ICP" in terminal.getvalue()
    before = terminal.getvalue()
    icp_rl.icp(X, y, env, progress=False)
    assert terminal.getvalue() == before
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""


def test_model_rejection_when_mechanism_of_y_changes():
    rng = np.random.default_rng(5)
    env = np.repeat([0, 1], 400)
    X = rng.normal(size=(800, 2))
    X[:, 0] += 2.0 * env
    y = np.where(env == 0, 1.0, -1.0) * X[:, 0] + rng.normal(size=800)
    result = icp_rl.icp(X, y, env)
    assert result.model_rejected
    assert result.conf_int is None and result.maximin is None
    assert np.all(result.pvalues == 1)
    assert result.causal_set == frozenset()
    assert "MODEL REJECTED" in result.summary()


def test_plot_renders_png_including_a_rejected_model(result, tmp_path):
    pytest.importorskip("matplotlib")
    path = tmp_path / "icp.png"
    result.plot(path=str(path))
    assert path.stat().st_size > 5000
    rng = np.random.default_rng(5)
    env = np.repeat([0, 1], 400)
    X = rng.normal(size=(800, 2))
    X[:, 0] += 2.0 * env
    y = np.where(env == 0, 1.0, -1.0) * X[:, 0] + rng.normal(size=800)
    rejected = icp_rl.icp(X, y, env)
    path2 = tmp_path / "rejected.png"
    rejected.plot(path=str(path2))
    assert path2.stat().st_size > 5000


def test_coefficients_are_compact_until_read_and_json_stays_bounded():
    rng = np.random.default_rng(11)
    env = np.repeat([0, 1], 200)
    X = rng.normal(size=(400, 10))
    y = rng.normal(size=400)  # nothing matters: (almost) every set is accepted
    result = icp_rl.icp(X, y, env, alpha=1e-6)
    coef = result.coefficients
    assert not coef._dense  # nothing dense built yet
    est_j, se_j = coef.for_variable(3)
    assert not coef._dense
    dense = coef.estimate
    rows = coef.included[:, 3]
    np.testing.assert_array_equal(dense[rows, 3], est_j)
    np.testing.assert_array_equal(coef.std_error[rows, 3], se_j)
    for i, S in enumerate(result.accepted_sets):
        assert set(np.flatnonzero(coef.included[i])) == set(S)
    small = result.to_dict(include_accepted=False, include_set_pvalues=False)
    assert small["accepted_sets"] is None and small["coefficients"] is None
    assert small["n_accepted"] == len(result.accepted_sets) > 1000
    full = result.to_dict()
    assert len(full["accepted_sets"]) == full["n_accepted"]
