"""TransitionTable without copies, the transition layout, and streamed Parquet sources:
every path gives the in-memory answer, and bad input is one clear error."""

from __future__ import annotations

import pickle

import numpy as np
import pandas as pd
import pytest

import icp_rl
from icp_rl.causal.moments import EnvironmentMoments, MomentAccumulator
from icp_rl.cli import main as cli
from icp_rl.rl import TransitionLayout, TransitionTable, transition_moments
from icp_rl.rl.logged import table_moments


def logged(seed=0, n=400, labels=("lo", "mid", "hi")):
    """x1' = x1 + e, x2' = x1 + e, x3' = x3 + a + e, r = x2; interventions scale x1, x3."""
    rng = np.random.default_rng(seed)
    tables = []
    for e, scale in zip(labels, (0.5, 1.0, 2.0)):
        before = rng.normal(size=(n, 3)) * scale
        noise = rng.normal(size=(n, 6))
        a = rng.normal(size=(n, 1))
        x = np.column_stack([before[:, 0] + scale * noise[:, 0], before[:, 0] + noise[:, 1],
                             before[:, 2] + scale * noise[:, 2]])
        nxt = np.column_stack([x[:, 0] + scale * noise[:, 3], x[:, 0] + noise[:, 4],
                               x[:, 2] + scale * noise[:, 5] + 0.5 * a[:, 0]])
        tables.append(TransitionTable(x, a, x[:, 1] + 100.0, nxt, environment=e,
                                      episode=np.arange(n) // 20))
    return TransitionTable.concatenate(tables)


def interleave(table, seed=0):
    """Rows shuffled, so environments alternate within every batch."""
    return table.select(np.random.default_rng(seed).permutation(len(table)))


def same_selection(a, b, tol=1e-8):
    assert a.state_indices == b.state_indices
    assert a.environments == b.environments
    assert set(a.per_target) == set(b.per_target)
    for k in a.per_target:
        np.testing.assert_allclose(a.per_target[k].pvalues, b.per_target[k].pvalues,
                                   rtol=tol, atol=1e-12)
        np.testing.assert_allclose(a.per_target[k].set_pvalues.max_excluding(),
                                   b.per_target[k].set_pvalues.max_excluding(), rtol=tol,
                                   atol=1e-12)


# ------------------------------------------------------------------ the table itself
def test_import_icp_rl_and_in_memory_analysis_never_import_dask():
    import subprocess
    import sys

    code = ("import sys, numpy as np, icp_rl\n"
            "from icp_rl.rl import TransitionTable\n"
            "rng = np.random.default_rng(0)\n"
            "t = TransitionTable(rng.normal(size=(60, 2)), [], rng.normal(size=60),\n"
            "                    rng.normal(size=(60, 2)), environment=np.repeat([0, 1], 30))\n"
            "icp_rl.select_causal_state(t.to_dataframe())\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('dask', 'distributed')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"



def test_table_keeps_float64_arrays_without_copying_and_leaves_them_writable():
    rng = np.random.default_rng(0)
    obs, act, rew, nxt = (rng.normal(size=(50, 3)), rng.normal(size=(50, 2)),
                          rng.normal(size=50), rng.normal(size=(50, 3)))
    t = TransitionTable(obs, act, rew, nxt, environment=np.repeat(["a", "b"], 25))
    for mine, theirs in [(t.observations, obs), (t.actions, act), (t.rewards, rew),
                         (t.next_observations, nxt)]:
        assert np.shares_memory(mine, theirs)
        assert not mine.flags.writeable
        with pytest.raises(ValueError):
            mine[0] = 1.0
    assert obs.flags.writeable  # the caller's array is untouched
    with pytest.raises(AttributeError, match="immutable"):
        t.rewards = rew
    same = t.with_accounting(extra=1)
    assert np.shares_memory(same.observations, obs) and same.accounting["extra"] == 1


def test_environment_is_integer_codes_with_a_label_list():
    t = logged(n=10)
    assert t.environment_codes.dtype == np.int64
    assert t.environment_labels == ("lo", "mid", "hi")
    assert t.environment.tolist() == ["lo"] * 10 + ["mid"] * 10 + ["hi"] * 10
    sub = t.select(t.environment_codes != 1)  # a label no row uses is dropped
    assert sub.environment_labels == ("lo", "hi")
    assert sub.environment_codes.tolist() == [0] * 10 + [1] * 10
    both = TransitionTable.concatenate([sub, t])
    assert both.environment_labels == ("lo", "hi", "mid")
    assert both.environment.tolist() == sub.environment.tolist() + t.environment.tolist()
    ints = t.with_environment(np.repeat([7, 3, 7], 10))
    assert ints.environment_labels == (7, 3) and ints.environment.dtype == np.int64
    back = pickle.loads(pickle.dumps(t))
    assert back.environment_labels == t.environment_labels
    np.testing.assert_array_equal(back.observations, t.observations)
    with pytest.raises(ValueError, match="codes must lie in 0..1"):
        TransitionTable(np.zeros((2, 1)), [], np.zeros(2), np.zeros((2, 1)),
                        environment=[0, 2], environment_labels=["a", "b"])
    with pytest.raises(ValueError, match="missing labels"):
        TransitionTable(np.zeros((2, 1)), [], np.zeros(2), np.zeros((2, 1)),
                        environment=np.array(["a", None], dtype=object))


def test_thinning_counts_positions_per_environment_and_episode():
    t = logged(n=40)
    thin = t.thin(4)
    assert len(thin) == 3 * 40 // 4
    assert thin.accounting["thinned_away"] == len(t) - len(thin)
    # The first step of every (environment, episode) is kept.
    for code in range(3):
        rows = t.environment_codes == code
        assert set(thin.episode[thin.environment_codes == code]) == set(t.episode[rows])


# ------------------------------------------------------------------ the layout
def test_dataframe_and_parquet_round_trip_in_the_cli_layout(tmp_path):
    pytest.importorskip("pyarrow")
    t = logged(n=30)
    df = t.to_dataframe()
    assert list(df.columns) == ["obs_x1", "obs_x2", "obs_x3", "action_a1", "reward",
                                "next_obs_x1", "next_obs_x2", "next_obs_x3", "environment",
                                "episode", "terminated", "truncated"]
    path = tmp_path / "log.parquet"
    t.to_parquet(path, row_group_size=25)
    for back in (TransitionTable.from_dataframe(df), TransitionTable.read_parquet(path),
                 icp_rl.rl.as_transition_table(df)):
        for field in ("observations", "actions", "rewards", "next_observations", "episode",
                      "terminated", "truncated", "environment_codes"):
            np.testing.assert_array_equal(getattr(back, field), getattr(t, field))
        assert back.environment_labels == t.environment_labels
        assert back.state_names == t.state_names and back.action_names == t.action_names
        assert dict(back.accounting) == {"read": len(t), "kept": len(t)}


def test_layout_errors_list_expected_and_found_columns():
    df = logged(n=5).to_dataframe()
    with pytest.raises(ValueError, match=r"no next-state column\(s\) \['next_obs_x2'\].*"
                                         r"expected the layout obs_<name>.*found columns"):
        TransitionTable.from_dataframe(df.drop(columns="next_obs_x2"))
    with pytest.raises(ValueError, match="no environment column 'environment'"):
        TransitionTable.from_dataframe(df.drop(columns="environment"))
    with pytest.raises(ValueError, match="no reward column 'reward'"):
        TransitionTable.from_dataframe(df.rename(columns={"reward": "r"}))
    with pytest.raises(ValueError, match="no state columns"):
        TransitionTable.from_dataframe(df[["reward", "environment"]])
    bad = df.copy()
    bad.loc[3, "obs_x1"] = np.nan
    with pytest.raises(ValueError, match=r"column 'obs_x1' has 1 missing, NaN or infinite "
                                         r"value\(s\), first at row 3"):
        TransitionTable.from_dataframe(bad)
    text = df.astype({"obs_x2": str})
    with pytest.raises(TypeError, match="column 'obs_x2' must be numeric"):
        TransitionTable.from_dataframe(text)
    renamed = df.rename(columns={"environment": "env", "reward": "r"})
    layout = dict(environment="env", reward="r")
    assert len(TransitionTable.from_dataframe(renamed, **layout)) == 15
    assert TransitionLayout(**layout).matches(renamed.columns)


# ------------------------------------------------------------------ moments, one pass
def test_chunked_moments_equal_a_plain_row_reference_on_hostile_data():
    rng = np.random.default_rng(3)
    n = 5000
    Z = rng.normal(size=(n, 4)) * np.array([1e-3, 1.0, 1e4, 1.0]) + np.array(
        [1e6, -3.0, 0.0, 1e8])  # large offsets, very different scales
    codes = rng.integers(0, 3, size=n)
    acc = MomentAccumulator(4)
    for start in range(0, n, 777):  # ragged chunks, environments interleaved
        acc.add(Z[start:start + 777], codes[start:start + 777])
    got = acc.result(3)
    for k in range(3):
        rows = Z[codes == k]
        centred = rows - rows.mean(axis=0)
        ref = centred.T @ centred  # plain reference
        np.testing.assert_allclose(got.per_environment[k].mean, rows.mean(axis=0),
                                   rtol=1e-12)
        np.testing.assert_allclose(got.per_environment[k].raw_comoment(), ref, rtol=1e-8,
                                   atol=1e-8 * np.abs(ref).max())
    sub = got.select(np.array([3, 1]))
    direct = EnvironmentMoments.from_arrays(Z[:, [3]], Z[:, 1], codes, 3)
    for a, b in zip(sub.per_environment, direct.per_environment):
        ra, rb = a.raw_comoment(), b.raw_comoment()
        scale = np.sqrt(np.outer(np.diag(rb), np.diag(rb)))
        # rounding of values near 1e8 (eps 1e-16) is 1e-8 per row, relative to the scale
        assert np.all(np.abs(ra - rb) <= 1e-9 * scale)


def test_chunked_moments_survive_columns_whose_squares_under_or_overflow():
    rng = np.random.default_rng(8)
    base = rng.normal(size=(3000, 3))
    codes = np.repeat([0, 1, 2], 1000)
    for factors in ([1e-160, 1.0, 1e155], [1.0, 1.0, 1.0]):
        Z = base * np.array(factors)
        acc = MomentAccumulator(3)
        for start in range(0, 3000, 512):
            acc.add(Z[start:start + 512], codes[start:start + 512])
        got = acc.result(3)
        for k in range(3):
            m = got.per_environment[k]
            assert np.all(np.isfinite(m.comoment)) and np.all(m.comoment.diagonal() > 0)
            rows = base[codes == k]
            centred = rows - rows.mean(axis=0)
            ref = centred.T @ centred  # in units where every column is O(1)
            ratio = np.asarray(factors) / m.scale
            np.testing.assert_allclose(m.comoment * np.outer(ratio, ratio) ** -1, ref,
                                       rtol=1e-10, atol=1e-10 * np.abs(ref).max())
            np.testing.assert_allclose(m.mean / np.asarray(factors), rows.mean(axis=0),
                                       rtol=1e-10, atol=1e-12)


def test_one_pass_misa_equals_icp_on_the_rows():
    """Moments computed once, sub-blocks per target == icp() re-reading the rows."""
    t = interleave(logged(seed=4))
    fast = icp_rl.select_causal_state(t, alpha=0.05)
    calls = []

    def rows_test(r_in, r_out):  # a callable test forces the row path; same statistic
        from scipy import stats
        calls.append(1)
        return float(stats.ttest_ind(r_in, r_out, equal_var=False).pvalue)

    assert fast.state_names == ("x1", "x2")
    for target, res in fast.per_target.items():
        X = pd.DataFrame(t.observations, columns=list(t.state_names))
        y = t.rewards if target == "reward" else t.next_observations[
            :, t.state_names.index(target)]
        ref = icp_rl.causal.icp_from_arrays(X, y, t.environment, alpha=0.05 / 4,
                                            covariates=t.actions, family="gaussian")
        np.testing.assert_allclose(res.pvalues, ref.pvalues, rtol=1e-8, atol=1e-12)
        assert res.model_rejected == ref.model_rejected
        if ref.conf_int is not None:
            np.testing.assert_allclose(res.conf_int, ref.conf_int, rtol=1e-8, atol=1e-10)
        assert res.environments == ref.environments
    slow = icp_rl.select_causal_state(t, alpha=0.05, test=rows_test)
    assert calls and slow.accounting == fast.accounting
    # the model-irrelevance check from the moments equals the one from the rows
    from icp_rl.abstractions.model_irrelevance import irrelevance_from_table

    ref = irrelevance_from_table(t, fast.state_indices, 0.05, "covariate")
    assert fast.model_irrelevance.pvalues.keys() == ref.pvalues.keys()
    for key, p in ref.pvalues.items():
        assert fast.model_irrelevance.pvalues[key] == pytest.approx(p, rel=1e-8, abs=1e-12)


# ------------------------------------------------------------------ Parquet streamed
@pytest.fixture
def parquet_files(tmp_path):
    pytest.importorskip("pyarrow")
    t = interleave(logged(seed=5))
    parts = np.array_split(np.arange(len(t)), 3)
    folder = tmp_path / "logs"
    folder.mkdir()
    for i, rows in enumerate(parts):
        t.select(rows).to_parquet(folder / f"part-{i}.parquet", row_group_size=97)
    return t, folder


def test_streamed_parquet_gives_the_in_memory_selection(parquet_files):
    import pyarrow.dataset as ds

    t, folder = parquet_files
    memory = icp_rl.select_causal_state(t)
    for source in (folder, str(folder / "*.parquet"), ds.dataset(str(folder))):
        streamed = icp_rl.select_causal_state(source)
        same_selection(streamed, memory)
        assert streamed.accounting["read"] == streamed.accounting["kept"] == len(t)
        assert streamed.accounting["files"] == 3
        assert streamed.n_transitions == len(t)
    small = transition_moments(folder, batch_rows=50)
    assert small.accounting["batches"] >= len(t) // 50
    ref = table_moments(t)
    for a, b in zip(small.stats.moments.per_environment, ref.stats.moments.per_environment):
        assert a.n == b.n
        np.testing.assert_allclose(a.raw_comoment(), b.raw_comoment(), rtol=1e-9, atol=1e-9)
    assert small.labels == ref.labels == t.environment_labels


def test_icp_front_door_takes_column_names(parquet_files, tmp_path):
    t, folder = parquet_files
    df = t.to_dataframe()
    preds = ["obs_x1", "obs_x2", "obs_x3"]
    ref = icp_rl.causal.icp_from_arrays(df[preds], df["next_obs_x2"].to_numpy(),
                                        df["environment"], covariates=df[["action_a1"]],
                                        family="gaussian")
    for source in (folder, df):
        got = icp_rl.icp(source, target="next_obs_x2", environment="environment",
                         predictors=preds, covariates=["action_a1"], batch_rows=64)
        assert got.causal_names == ref.causal_names == ("obs_x1",)
        np.testing.assert_allclose(got.pvalues, ref.pvalues, rtol=1e-8, atol=1e-12)
        assert any("read" in note for note in got.notes)
    with pytest.raises(ValueError, match="no target column 'nope'"):
        icp_rl.icp(folder, target="nope", environment="environment")
    with pytest.raises(TypeError, match="needs target= and environment="):
        icp_rl.icp(folder)
    with pytest.raises(TypeError, match="must be numeric"):  # default predictors: all
        icp_rl.icp(df.assign(note="x"), target="reward", environment="environment")


def test_cli_streams_parquet_directories_and_globs(parquet_files, capsys, tmp_path):
    t, folder = parquet_files
    memory = icp_rl.select_causal_state(t)
    for arg in (str(folder), str(folder / "*.parquet")):
        out = tmp_path / "state.json"
        assert cli(["select-state", arg, "--env", "environment", "--quiet", "--batch-rows",
                    "100", "--json", str(out)]) == 0
        assert f"selected state: {', '.join(memory.state_names)}" in capsys.readouterr().out
        import json
        payload = json.loads(out.read_text())
        assert payload["accounting"]["read"] == len(t) and payload["accounting"]["files"] == 3
    assert cli(["icp", str(folder), "--target", "next_obs_x2", "--env", "environment",
                "--predictors", "obs_x1", "obs_x2", "obs_x3", "--quiet"]) == 0
    assert "obs_x1" in capsys.readouterr().out
    assert cli(["select-state", str(folder), "--env", "nope", "--quiet"]) == 2
    assert "no environment column 'nope'" in capsys.readouterr().err


# ------------------------------------------------------------------ bad Parquet input
def test_bad_parquet_input_is_one_error_naming_file_and_column(parquet_files, tmp_path):
    t, folder = parquet_files
    df = t.select(np.arange(20)).to_dataframe()
    # a file that is not Parquet, among good ones
    (folder / "zz-notes.parquet").write_text("not parquet")
    with pytest.raises(ValueError, match=r"zz-notes\.parquet: not a readable Parquet file"):
        icp_rl.select_causal_state(folder)
    (folder / "zz-notes.parquet").unlink()
    # mixed dtypes across files
    df.astype({"obs_x2": "float32"}).to_parquet(folder / "zz-mixed.parquet")
    with pytest.raises(TypeError, match=r"zz-mixed\.parquet: column 'obs_x2' has type "
                                        r"float but double in .*part-0\.parquet"):
        icp_rl.select_causal_state(folder)
    (folder / "zz-mixed.parquet").unlink()
    # a file missing a column
    df.drop(columns="next_obs_x3").to_parquet(folder / "zz-missing.parquet")
    with pytest.raises(ValueError, match=r"zz-missing\.parquet: no column\(s\) "
                                         r"\['next_obs_x3'\]"):
        icp_rl.select_causal_state(folder)
    (folder / "zz-missing.parquet").unlink()
    # environment column absent everywhere: the layout error lists what was found
    lone = tmp_path / "lone.parquet"
    df.drop(columns="environment").to_parquet(lone)
    with pytest.raises(ValueError, match=r"lone\.parquet has no environment column "
                                         r"'environment'; expected the layout"):
        icp_rl.select_causal_state(lone)
    # NaN and null values: the file, the column, the row
    nan = df.copy()
    nan.loc[7, "reward"] = np.nan
    nan.to_parquet(tmp_path / "nan.parquet")
    with pytest.raises(ValueError, match=r"nan\.parquet: column 'reward' has 1 missing"):
        icp_rl.select_causal_state(tmp_path / "nan.parquet")
    inf = df.copy()
    inf.loc[9, "obs_x3"] = np.inf
    inf.to_parquet(tmp_path / "inf.parquet")
    with pytest.raises(ValueError, match=r"inf\.parquet: column 'obs_x3' has 1 NaN or "
                                         r"infinite value\(s\) in this batch, first at row 9"):
        icp_rl.select_causal_state(tmp_path / "inf.parquet")
    labels = df.astype({"environment": object})
    labels.loc[2, "environment"] = None
    labels.to_parquet(tmp_path / "label.parquet")
    with pytest.raises(ValueError, match=r"label\.parquet: column 'environment' has 1 "
                                         "missing environment label"):
        icp_rl.select_causal_state(tmp_path / "label.parquet")
    with pytest.raises(ValueError, match="no files match"):
        icp_rl.select_causal_state(str(tmp_path / "none-*.parquet"))
    with pytest.raises(FileNotFoundError, match="no such file"):
        icp_rl.select_causal_state(str(tmp_path / "absent.parquet"))
    with pytest.raises(ValueError, match="every= thins episodes in memory"):
        icp_rl.select_causal_state(folder, every=2)
    with pytest.raises(TypeError, match="environments= is for a single in-memory buffer"):
        icp_rl.select_causal_state(folder, environments=np.zeros(len(t)))
