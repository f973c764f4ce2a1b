"""The command line on bad and unusual input: one-line errors that name the right option,
no option silently ignored, strict JSON, and the sources users have (.npz, Minari ids,
Stable-Baselines3 buffer files)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from icp_rl.cli import main as cli
from icp_rl.demo import example_data
from icp_rl.demo import main as demo


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.fixture
def icp_csv(tmp_path):
    X, y, env = example_data(200, seed=2)
    df = X.copy()
    df["Y"], df["E"] = y, env
    path = tmp_path / "data.csv"
    df.to_csv(path, index=False)
    return path


@pytest.mark.parametrize("argv, message", [
    (["--target", "Y", "--env", "E", "--predictors", "Y", "X1"],
     "--predictors includes the --target column 'Y'"),
    (["--target", "Y", "--env", "E", "--predictors", "E", "X1"],
     "--predictors includes the --env column 'E'"),
    (["--target", "Y", "--env", "E", "--predictors", "X1", "X1"], "more than once"),
    (["--target", "Y", "--env", "Y"], "--target and --env both name column 'Y'"),
    (["--target", "X1", "--env", "X2"], "['E'] are not numeric"),
    (["--target", "Y", "--env", "E", "--max-preselected", "3"],
     "--max-preselected applies only with --preselection"),
    (["--target", "Y", "--env", "E", "--max-set-size", "-1"], "argument --max-set-size"),
    (["--target", "Y", "--env", "E", "--alpha", "nan"], "argument --alpha: must be finite"),
    (["--target", "Y"], "required: --env"),
])
def test_icp_errors_name_the_option(icp_csv, capsys, argv, message):
    assert cli(["icp", str(icp_csv), *argv]) == 2
    line = one_line_error(capsys)
    assert message in line, line


def test_icp_non_numeric_default_predictor_points_to_predictors(icp_csv, capsys):
    assert cli(["icp", str(icp_csv), "--target", "X1", "--env", "X2"]) == 2
    assert "--predictors" in one_line_error(capsys)


def test_header_only_and_empty_csv(tmp_path, capsys):
    (tmp_path / "h.csv").write_text("X1,Y,E\n")
    (tmp_path / "e.csv").write_text("")
    assert cli(["icp", str(tmp_path / "h.csv"), "--target", "Y", "--env", "E"]) == 2
    assert "header but no data rows" in one_line_error(capsys)
    assert cli(["icp", str(tmp_path / "e.csv"), "--target", "Y", "--env", "E"]) == 2
    assert "is empty" in one_line_error(capsys)


@pytest.mark.parametrize("argv", [["icp"], ["nosuch"], ["icp", "x.csv", "--bogus"], []])
def test_usage_errors_are_one_line_exit_2(capsys, argv):
    assert cli(argv) == 2
    line = one_line_error(capsys)
    assert "error:" in line and "--help" in line


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "-1"], "--seeds: must be >= 1"),
    (["--seeds", "x"], "expected an integer"),
    (["--json", "o.json"], "--json cannot be used without --icp"),
    (["--icp", "--seeds", "2"], "--seeds cannot be used with --icp"),
])
def test_demo_arguments(capsys, argv, message):
    assert demo(argv) == 2
    assert message in one_line_error(capsys)


def test_cli_demo_negative_seeds(capsys):
    assert cli(["demo", "--seeds", "-1"]) == 2
    assert "--seeds: must be >= 1" in one_line_error(capsys)


def test_json_is_strict_for_an_infinite_label(tmp_path, capsys):
    X, y, _ = example_data(150, seed=1)
    df = X.copy()
    df["Y"], df["E"] = y, np.repeat([0.0, math.inf, -math.inf], 150)
    df.to_csv(tmp_path / "d.csv", index=False)
    out = tmp_path / "o.json"
    assert cli(["icp", str(tmp_path / "d.csv"), "--target", "Y", "--env", "E", "--json",
                str(out), "--quiet"]) == 0

    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")

    data = json.loads(out.read_text(), parse_constant=refuse)
    assert [e["label"] for e in data["environments"]] == [0.0, "inf", "-inf"]


def test_result_to_dict_labels_are_strict_json():
    import icp_rl
    from icp_rl.causal.results import json_label

    X, y, _ = example_data(100, seed=0)
    env = np.repeat(np.array([np.float32(1.5), -np.inf, np.inf], dtype=object), 100)
    res = icp_rl.icp(X, y, env)
    json.dumps(res.to_dict(), allow_nan=False)  # raises on NaN/Infinity
    assert [json_label(v) for v in (np.int64(2), np.inf, "a", None)] == [2, "inf", "a", "None"]


# ---- select-state sources -------------------------------------------------------------


@pytest.fixture(scope="module")
def tables():
    pytest.importorskip("gymnasium")
    from icp_rl.rl.adapters import collect_transitions
    from icp_rl.rl.envs import paper_linear_family

    return {label: collect_transitions(env, None, 1500, seed=i, environment=label)
            for i, (label, env) in enumerate(paper_linear_family().items())}


def save_npz(path, table, environment=None):
    arrays = dict(observations=table.observations, actions=table.actions,
                  rewards=table.rewards, next_observations=table.next_observations,
                  terminals=table.terminated, timeouts=table.truncated)
    if environment is not None:
        arrays["environment"] = environment
    np.savez(path, **arrays)


def test_reward_column_with_the_state_prefix(tables, tmp_path, capsys):
    from icp_rl.rl import TransitionTable

    t = TransitionTable.concatenate(list(tables.values()))
    df = pd.DataFrame({f"obs_{n}": t.observations[:, j] for j, n in enumerate(t.state_names)})
    for j, n in enumerate(t.state_names):
        df[f"next_obs_{n}"] = t.next_observations[:, j]
    df["obs_score"], df["env"] = t.rewards, np.asarray(t.environment, dtype=str)
    df.to_csv(tmp_path / "t.csv", index=False)
    assert cli(["select-state", str(tmp_path / "t.csv"), "--env", "env", "--reward",
                "obs_score", "--quiet"]) == 0
    assert "selected state: x1, x2" in capsys.readouterr().out


def test_npz_errors(tables, tmp_path, capsys):
    t = tables["train_0"]
    labelled = tmp_path / "l.npz"
    save_npz(labelled, t, np.full(len(t), "a"))
    cases = {
        ("--env-label", "b"): "--env-label 'b' would be ignored",
        ("--env", "environment"): "--env applies to CSV/Parquet tables only",
        ("--reward", "r"): "--reward applies to CSV/Parquet tables only",
        ("--no-next",): "--no-next applies to CSV/Parquet tables only",
    }
    for extra, message in cases.items():
        assert cli(["select-state", str(labelled), *extra]) == 2
        assert message in one_line_error(capsys)
    np.save(tmp_path / "single.npy", np.zeros(3))
    (tmp_path / "single.npy").rename(tmp_path / "single.npz")
    (tmp_path / "empty.npz").write_bytes(b"")
    (tmp_path / "cut.npz").write_bytes(labelled.read_bytes()[:2000])
    np.savez(tmp_path / "obj.npz", observations=np.array([{"a": 1}], dtype=object))
    np.savez(tmp_path / "keys.npz", observations=np.zeros((3, 2)))
    for name, message in [("single", "holds a single array"), ("empty", "not a readable"),
                          ("cut", "not a readable"), ("obj", "holds Python objects"),
                          ("keys", "lacks the array(s) ['actions', 'rewards']"),
                          ("missing", "no such file")]:
        assert cli(["select-state", str(tmp_path / f"{name}.npz"), "--env-label", "a"]) == 2
        assert message in one_line_error(capsys), name


def test_several_npz_sources_are_several_environments(tables, tmp_path, capsys):
    paths = []
    for label, t in tables.items():
        paths.append(str(tmp_path / f"{label}.npz"))
        save_npz(paths[-1], t)
    out = tmp_path / "s.json"
    assert cli(["select-state", *paths, "--quiet", "--json", str(out)]) == 0
    assert "selected state: x1, x2" in capsys.readouterr().out
    assert json.loads(out.read_text())["environments"] == list(tables)  # named by file
    assert cli(["select-state", *paths, "--env-label", "a", "--quiet"]) == 2
    assert "given 1 time(s) for 3 source(s)" in one_line_error(capsys)
    assert cli(["select-state", *paths, "--env-label", "a", "--env-label", "a",
                "--env-label", "b", "--quiet"]) == 2
    assert "share an environment label" in one_line_error(capsys)
    assert cli(["select-state", paths[0], "--quiet"]) == 2
    assert "no environment labels; pass --env-label" in one_line_error(capsys)


def test_minari_dataset_ids(tables, tmp_path, monkeypatch, capsys):
    minari = pytest.importorskip("minari")
    import warnings

    import gymnasium as gym
    from minari.data_collector.episode_buffer import EpisodeBuffer

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    ids = []
    for label, t in tables.items():
        episodes = []
        for k in np.unique(t.episode):
            rows = np.flatnonzero(t.episode == k)
            obs = np.vstack([t.observations[rows], t.next_observations[rows[-1:]]])
            episodes.append(EpisodeBuffer(
                id=int(k), observations=list(obs), actions=list(t.actions[rows]),
                rewards=list(t.rewards[rows]), terminations=list(t.terminated[rows]),
                truncations=list(t.truncated[rows] | (rows == rows[-1]))))
        ids.append(f"linear/{label}-v0")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            minari.create_dataset_from_buffers(
                ids[-1], episodes, algorithm_name="random",
                observation_space=gym.spaces.Box(-np.inf, np.inf, (3,)),
                action_space=gym.spaces.Box(-1, 1, (t.action_dim,)))
    assert cli(["select-state", *ids, "--quiet"]) == 0
    assert "selected state: x1, x2" in capsys.readouterr().out
    assert cli(["select-state", "linear/none-v0", ids[0], "--quiet"]) == 2
    assert "no such file, and no local Minari dataset" in one_line_error(capsys)


def test_sb3_buffer_files_need_trust_pickle(tables, tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from stable_baselines3.common.buffers import ReplayBuffer
    from stable_baselines3.common.save_util import save_to_pkl

    paths = []
    for label, t in tables.items():
        buffer = ReplayBuffer(len(t), gym.spaces.Box(-np.inf, np.inf, (3,)),
                              gym.spaces.Box(-1, 1, (t.action_dim,)), device="cpu",
                              handle_timeout_termination=True)
        for i in range(len(t)):
            buffer.add(t.observations[i:i + 1], t.next_observations[i:i + 1],
                       t.actions[i:i + 1], t.rewards[i:i + 1],
                       np.array([t.terminated[i] or t.truncated[i]]),
                       [{"TimeLimit.truncated": bool(t.truncated[i])}])
        paths.append(str(tmp_path / f"{label}.pkl"))
        save_to_pkl(paths[-1], buffer)
    assert cli(["select-state", *paths, "--quiet"]) == 2
    assert "read only with --trust-pickle" in one_line_error(capsys)
    assert cli(["select-state", *paths, "--trust-pickle", "--quiet"]) == 0
    assert "selected state: x1, x2" in capsys.readouterr().out
    save_to_pkl(str(tmp_path / "other.pkl"), {"not": "a buffer"})
    assert cli(["select-state", str(tmp_path / "other.pkl"), paths[0], "--trust-pickle"]) == 2
    assert "not a Stable-Baselines3 replay buffer" in one_line_error(capsys)
