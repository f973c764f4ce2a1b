"""The pieces of linear MISA's search (``CausalStateSearch``) and its settings, one at a
time: each method called directly on a small design, each level checked where it is
used."""

from __future__ import annotations

import inspect
import math
from types import SimpleNamespace

import numpy as np
import pytest

import icp_rl
from icp_rl.abstractions.causal_state import REWARD
from icp_rl.abstractions.linear_misa import as_environment_table
from icp_rl.abstractions.misa_data import misa_data
from icp_rl.abstractions.misa_search import CausalStateSearch, ModelRejectedError
from icp_rl.abstractions.misa_settings import MisaSettings, per_test_level
from icp_rl.rl import TransitionTable


def paper_tables(seed=0, n=400, scales=(0.5, 1.0, 2.0), env_column=False):
    """x1' = x1 + e1, x2' = x1 + e2, x3' = x3 + e3, r = x2, with one action (no effect);
    the environments scale the noise of x1 and x3 (so next x1's model is rejected). With
    ``env_column``: a fourth state column ``env`` holding the environment's number."""
    rng = np.random.default_rng(seed)
    tables = []
    for e, s in enumerate(scales):
        before = rng.normal(size=(n, 3)) * s
        noise = rng.normal(size=(n, 6))
        x = np.column_stack([before[:, 0] + s * noise[:, 0], before[:, 0] + noise[:, 1],
                             before[:, 2] + s * noise[:, 2]])
        nxt = np.column_stack([x[:, 0] + s * noise[:, 3], x[:, 0] + noise[:, 4],
                               x[:, 2] + s * noise[:, 5]])
        names = ["x1", "x2", "x3"]
        if env_column:
            x = np.column_stack([x, np.full(n, float(e))])
            nxt = np.column_stack([nxt, np.full(n, float(e))])
            names.append("env")
        tables.append(TransitionTable(x, rng.normal(size=(n, 1)), x[:, 1], nxt,
                                      environment=e, state_names=names, action_names=["a"]))
    return tables


def masked_parent_tables(seed=0, n=600, scales=(0.5, 1.0, 2.0)):
    """r = x1 + 0.5 x2* + eta with x2 = x2* + 0.05 u and x4 = x2 + x3 + 0.01 v: ICP accepts
    {x1} for the reward and the leave-one-out fallback cannot find x2 (tests/
    test_misa_forward.py), so the self-check's gap is closed by a forward step."""
    rng = np.random.default_rng(seed)
    tables = []
    for e, s in enumerate(scales):
        x1 = s * rng.normal(size=n)
        x2_clean = rng.normal(size=n)
        x2 = x2_clean + 0.05 * rng.normal(size=n)
        x3 = rng.normal(size=n)
        x = np.column_stack([x1, x2, x3, x2 + x3 + 0.01 * rng.normal(size=n)])
        nxt = rng.normal(size=x.shape)
        nxt[:, 0] += 0.5 * x1
        tables.append(TransitionTable(x, np.zeros((n, 0)), x1 + 0.5 * x2_clean
                                      + rng.normal(size=n), nxt, environment=e))
    return tables


def search_of(tables, alpha=0.05, bonferroni="calls", **kw):
    """The search select_causal_state(tables, alpha, bonferroni=..., **kw) runs."""
    settings = MisaSettings.from_arguments(alpha, **kw)
    data = misa_data(tables, None, 1, settings.needs_rows, as_environment_table)
    level = per_test_level(settings.alpha, data.state_dim, bonferroni, settings.method)
    return CausalStateSearch(data, settings, level)


class Recording(CausalStateSearch):
    """Records the targets searched and the level of every fallback, forward step and
    self-check."""

    def __init__(self, *args):
        super().__init__(*args)
        self.searched, self.levels = [], []

    def search_target(self, target):
        self.searched.append(target)
        super().search_target(target)

    def significant_parents(self, target, *, level):
        self.levels.append(("significant", target, level))
        return super().significant_parents(target, level=level)

    def forward_step(self, targets, *, level):
        self.levels.append(("forward", tuple(targets), level))
        super().forward_step(targets, level=level)

    def check_state(self, *, alpha):
        self.levels.append(("check", None, alpha))
        return super().check_state(alpha=alpha)


def recording(tables, **kw):
    search = search_of(tables, **kw)
    return Recording(search.data, search.settings, search.alpha_per_test)


# --- settings -----------------------------------------------------------------------------

def test_the_settings_take_select_causal_states_defaults():
    ours = inspect.signature(MisaSettings.from_arguments).parameters
    theirs = inspect.signature(icp_rl.select_causal_state).parameters
    for name, parameter in ours.items():
        assert parameter.default == theirs[name].default, name
    # every argument of select_causal_state goes to the settings, but the data's and the
    # Bonferroni split's (which needs the state dimension)
    assert set(theirs) - set(ours) == {"buffer", "environments", "every", "layout",
                                       "bonferroni"}


def test_the_settings_check_each_argument_by_name():
    with pytest.raises(ValueError, match="actions must be one of"):
        MisaSettings.from_arguments(0.05, actions="bogus")
    with pytest.raises(ValueError, match="on_rejected must be one of"):
        MisaSettings.from_arguments(0.05, on_rejected="bogus")
    with pytest.raises(ValueError, match="method='ias' needs model='linear'"):
        MisaSettings.from_arguments(0.05, method="ias", model="nonlinear")
    with pytest.raises(ValueError, match="bonferroni must be"):
        per_test_level(0.05, 3, "none", "icp")
    s = MisaSettings.from_arguments(0.05, model="nonlinear")
    assert s.needs_rows and s.search.test == "prediction_gain" and s.model_name == "nonlinear"
    assert per_test_level(0.05, 3, "calls", "icp") == 0.05 / 4
    assert per_test_level(0.05, 3, "paper", "icp") == 0.05 / 3
    assert per_test_level(0.05, 3, "paper", "ias") == 0.05 / 4


# --- the frontier and one target -----------------------------------------------------------

def test_the_frontier_visits_each_target_once():
    search = recording(paper_tables(), check=False)
    search.frontier = [REWARD, "x1", REWARD, "x3", "x1"]
    search.search_frontier()
    assert sorted(search.searched) == sorted(set(search.searched))
    assert set(search.searched) == search.visited == {REWARD, "x1", "x2", "x3"}
    assert search.searched[:2] == ["x1", "x3"]      # a stack: last in, first searched
    assert search.frontier == []
    assert set(search.per_target) == search.visited


def test_one_target_is_searched_at_alpha_per_test_and_adds_its_parents():
    search = search_of(paper_tables(), alpha=0.05)
    assert search.alpha_per_test == 0.05 / 4
    search.search_target(REWARD)
    result = search.per_target[REWARD]
    assert result.alpha == search.alpha_per_test
    assert search.selected == {1} and search.frontier == [REWARD, "x2"]
    edge = search.graph.edges["x2", REWARD]
    assert edge["source"] == "icp" and edge["pvalue"] == float(result.pvalues[1])
    assert edge["conf_int"] == tuple(map(float, result.conf_int[1]))
    assert search.unresolved == {} and search.fallback_pvalues == {}


def test_a_constant_target_is_noted_and_not_searched():
    tables = paper_tables()
    tables = [TransitionTable(t.observations, t.actions, np.ones(len(t)),
                              t.next_observations, environment=t.environment[0])
              for t in tables]
    search = search_of(tables)
    search.search_target(REWARD)
    assert search.per_target == {} and search.selected == set()
    assert search.notes == ["reward is constant in the data: it has no parents to find"]


def test_functions_of_the_environment_are_left_out_of_every_search():
    search = search_of(paper_tables(env_column=True), actions="candidate")
    assert search.candidates == [0, 1, 2, 4]          # env (3) is out, the action (4) in
    assert search.state_candidates == [0, 1, 2]
    assert search.graph.nodes["env"]["excluded"] == "constant within every environment"
    assert search.notes[0].startswith("env is constant within every environment")


def test_add_parents_selects_state_variables_only_and_keeps_the_first_edge():
    search = search_of(paper_tables(), actions="candidate")
    assert search.candidates == [0, 1, 2, 3]          # x1, x2, x3, the action a
    search.frontier.clear()
    search.add_parents(REWARD, [3, 0], {3: 0.01, 0: 0.02}, "significant")
    assert search.graph.edges["a", REWARD]["source"] == "significant"
    assert search.selected == {0} and search.frontier == ["x1"]
    search.add_parents(REWARD, [0], {0: 0.5}, "forward")
    assert search.graph.edges["x1", REWARD]["pvalue"] == 0.02
    assert search.frontier == ["x1"]                  # selected already


# --- fallbacks ---------------------------------------------------------------------------

def test_keep_all_adds_every_state_candidate_and_records_the_reason():
    search = search_of(paper_tables(env_column=True), on_rejected="keep_all",
                       actions="candidate")
    search.frontier.clear()
    search.fall_back(REWARD, "some reason")
    assert search.unresolved == {REWARD: "some reason; on_rejected='keep_all' took x1, x2, x3"}
    assert search.selected == {0, 1, 2}               # neither env nor the action
    assert search.frontier == ["x1", "x2", "x3"]
    assert search.graph.nodes[REWARD]["unresolved"]
    for name in ("x1", "x2", "x3"):
        edge = search.graph.edges[name, REWARD]
        assert edge["source"] == "keep_all" and math.isnan(edge["pvalue"])
    assert not search.graph.has_edge("a", REWARD) and search.fallback_pvalues == {}


def test_skip_takes_nothing_and_raise_names_the_target():
    search = search_of(paper_tables(), on_rejected="skip")
    search.fall_back("x1", "invariant model rejected")
    assert search.unresolved == {"x1": "invariant model rejected; on_rejected='skip' took "
                                       "nothing"}
    assert search.selected == set() and search.graph.number_of_edges() == 0
    search = search_of(paper_tables(), on_rejected="raise")
    with pytest.raises(ModelRejectedError, match="invariant model rejected for next x1"):
        search.fall_back("x1", "invariant model rejected")
    with pytest.raises(ModelRejectedError, match="for the reward;"):
        search.fall_back(REWARD, "not identified")


def test_the_significant_fallback_tests_each_candidate_at_alpha_per_test_over_them():
    search = recording(paper_tables())
    search.frontier.clear()
    search.fall_back("x1", "invariant model rejected")
    assert search.levels == [("significant", "x1", search.alpha_per_test / 3)]
    pv = search.fallback_pvalues["x1"]
    assert list(pv) == ["x1", "x2", "x3"]
    assert [v for v, p in pv.items() if p <= search.alpha_per_test / 3] == ["x1"]
    assert search.selected == {0}
    assert search.graph.edges["x1", "x1"]["pvalue"] == pv["x1"]
    assert search.unresolved["x1"] == ("invariant model rejected; on_rejected='significant' "
                                       "took x1")
    # the level decides: everything at 1, nothing at 0
    assert search.significant_parents("x1", level=1.0)[0] == [0, 1, 2]
    assert search.significant_parents("x1", level=0.0) == ([], {})


def test_a_rejected_model_goes_to_the_fallback():
    search = recording(paper_tables(), check=False)
    search.search_target("x1")
    assert search.per_target["x1"].model_rejected
    assert search.levels == [("significant", "x1", search.alpha_per_test / 3)]
    assert "x1" in search.unresolved


# --- the self-check and the forward step ------------------------------------------------------

def test_the_self_check_runs_at_alpha_and_flags_at_alpha_over_the_targets():
    search = recording(paper_tables(), alpha=0.1)
    search.run()
    assert search.levels[-1] == ("check", None, 0.1)
    assert search.irrelevance.alpha == 0.1 and not search.irrelevance.rejected
    check = SimpleNamespace(pvalues={"reward": 0.001, "next x1": 0.5, "next x2": 0.002})
    assert search.flagged_targets(check, level=0.005) == [REWARD, "x2"]
    assert search.flagged_targets(check, level=0.0005) == []


def test_the_forward_step_adds_the_most_significant_excluded_variable():
    search = recording(masked_parent_tables())
    search.search_frontier()
    assert search.selected == {0}                     # ICP: {x1} for the reward
    check = search.check_state(alpha=0.05)
    assert check.rejected
    flagged = search.flagged_targets(check, level=0.05 / len(check.pvalues))
    assert flagged == [REWARD]
    search.levels.clear()
    assert search.close_gaps(flagged)
    level = search.alpha_per_test / 4 ** 2             # m = 4 candidate state variables
    assert search.levels == [("significant", REWARD, search.alpha_per_test / 4),
                             ("forward", (REWARD,), level)]
    step = search.fallback_pvalues["reward [forward 1]"]
    assert list(step) == ["x2", "x3", "x4"] and min(step, key=step.get) == "x2"
    assert step["x2"] <= level and step["x2"] < step["x4"] < step["x3"]
    assert search.selected == {0, 1} and search.frontier == ["x2"]
    assert search.graph.edges["x2", REWARD] == {"pvalue": step["x2"], "conf_int": None,
                                                "source": "forward"}
    assert search.forward_steps == {REWARD: 1}
    assert search.unresolved[REWARD].endswith(
        f"; forward step 1 (the check's test given the selected state) took x2 "
        f"(p = {step['x2']:.3g})")


def test_a_forward_step_above_its_level_adds_nothing_and_says_so():
    search = search_of(masked_parent_tables())
    search.search_frontier()
    search.unresolved[REWARD] = "gap"
    search.forward_step([REWARD], level=-1.0)
    step = search.fallback_pvalues["reward [forward 1]"]
    assert search.selected == {0}
    assert search.unresolved[REWARD] == (
        f"gap; forward step 1: no excluded variable significant (smallest p = "
        f"{step['x2']:.3g} > -1)")
    search.forward_step([REWARD], level=1.0)          # step 2 takes the best one
    assert search.forward_steps == {REWARD: 2} and search.selected == {0, 1}
    search.selected = set(search.state_candidates)
    search.forward_step([REWARD], level=1.0)          # nothing left to test
    assert search.forward_steps == {REWARD: 2}


# --- the whole search and its result ---------------------------------------------------------

@pytest.mark.parametrize("tables, kw", [
    (paper_tables, {}), (paper_tables, {"method": "ias"}),
    (paper_tables, {"on_rejected": "keep_all", "check": False}),
    (masked_parent_tables, {}), (masked_parent_tables, {"on_rejected": "skip"})])
def test_run_is_select_causal_state(tables, kw):
    result = search_of(tables(), **kw).run()
    assert result.to_dict() == icp_rl.select_causal_state(tables(), **kw).to_dict()


def test_the_result_reports_the_search_state_and_can_be_built_twice():
    search = search_of(masked_parent_tables(), on_rejected="skip")
    first = search.run()
    assert first.model_irrelevance is search.irrelevance and search.irrelevance.rejected
    assert first.notes[-1].startswith("the model-irrelevance check rejects the selected")
    second = search.result()
    assert second.notes == first.notes and search.notes == list(first.notes[:-1])
    assert first.state_indices == tuple(sorted(search.selected)) == (0,)
    assert first.unresolved is search.unresolved and first.graph is search.graph
    assert first.graph.nodes["x1"]["selected"] and not first.graph.nodes["x2"]["selected"]
    assert first.alpha_per_test == search.alpha_per_test and first.alpha == 0.05
