"""One way in: every entry point reads its data through ``icp_rl.io.open_source``.

For each input that a user hit and that now works (one Parquet file per environment, with
or without an environment column of its own; a Hive-partitioned pyarrow Dataset whose
environment is a partition column; a renamed environment column; ``model_irrelevance_test``
on Parquet; transition tables and replay buffers as the tables of ``icp_rl.icp``), each entry
point (``icp``, ``invariant_ancestry_search``, ``select_causal_state``,
``model_irrelevance_test`` and the command line) gives what the same call gives on the
equivalent single DataFrame: ``to_dict()`` equal but for how the rows were read (the
"read from" note, ``accounting``). The same unsupported input is the same ``TypeError``
everywhere, and a file whose own environment labels differ from its key is the same
``ValueError`` everywhere (never relabelled).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import icp_rl
from icp_rl.cli import main
from icp_rl.rl import TransitionLayout, TransitionTable, from_d4rl

pytest.importorskip("pyarrow")

LABELS = ("g8", "g9", "h1")
PREDICTORS = ["obs_x1", "obs_x2", "obs_x3"]
SITE = TransitionLayout(environment="site")


def logged(n: int = 400, seed: int = 0) -> list[TransitionTable]:
    """r = x2 + e, x1' = 0.5 x1 + e, x2' = x1 + e, x3' = x3 + e; environments scale x."""
    rng = np.random.default_rng(seed)
    tables = []
    for label, s in zip(LABELS, (0.5, 1.0, 2.0)):
        x, e = rng.normal(size=(n, 3)) * s, rng.normal(size=(n, 4))
        nxt = np.column_stack([0.5 * x[:, 0] + e[:, 0], x[:, 0] + e[:, 1], x[:, 2] + e[:, 2]])
        tables.append(TransitionTable(x, rng.normal(size=(n, 1)), x[:, 1] + 0.1 * e[:, 3],
                                      nxt, environment=label))
    return tables


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """The single DataFrame and the files of the new cases, the same rows in each."""
    root = tmp_path_factory.mktemp("data_in")
    tables = logged()
    frame = TransitionTable.concatenate(tables).to_dataframe()
    (root / "bare").mkdir()
    for t in tables:
        label = t.environment_labels[0]
        t.to_parquet(root / f"{label}.parquet")  # holds its own label in 'environment'
        t.to_dataframe().drop(columns="environment").to_parquet(root / "bare" /
                                                                f"{label}.parquet")
        part = root / "hive" / f"env={label}"
        part.mkdir(parents=True)
        t.to_dataframe().drop(columns="environment").to_parquet(part / "part.parquet")
    frame.to_parquet(root / "all.parquet")
    renamed = frame.rename(columns={"environment": "site"})
    renamed.to_parquet(root / "site.parquet")
    return {"root": root, "tables": tables, "frame": frame, "renamed": renamed,
            "files": {label: str(root / f"{label}.parquet") for label in LABELS},
            "bare": {label: str(root / "bare" / f"{label}.parquet") for label in LABELS},
            "hive": str(root / "hive")}


def comparable(result) -> dict:
    """``to_dict()`` without how the rows were read ("read from" notes, accounting)."""
    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k != "accounting"}
        if isinstance(value, list):
            return [strip(v) for v in value
                    if not (isinstance(v, str) and v.startswith("read from "))]
        return value
    return strip(result if isinstance(result, dict) else result.to_dict())


def hive_dataset(data):
    ds = pytest.importorskip("pyarrow.dataset")
    return ds.dataset(data["hive"], partitioning="hive")


# ----------------------------------------------------------- the table entry points
@pytest.mark.parametrize("front", ["icp", "invariant_ancestry_search"])
def test_table_fronts_read_every_case_as_the_single_frame(data, front):
    """Mutation: ``BufferSource.streams_subsets = True`` (the moments of some transition
    columns selected from all of them, not read from the rows as the DataFrame's are)
    fails the TransitionTable cases; ``icp_rl.invariant_ancestry_search`` without its
    table front fails every case."""
    call = getattr(icp_rl, front)
    opts = {"target": "next_obs_x2", "predictors": PREDICTORS, "covariates": ["action_a1"]}
    expected = comparable(call(data["frame"], environment="environment", **opts))
    cases = {"files with their labels": (data["files"], "environment"),
             "files without labels": (data["bare"], "environment"),
             "Hive dataset": (hive_dataset(data), "env"),
             "Hive directory": (data["hive"], "env"),
             "renamed column": (data["renamed"], "site"),
             "TransitionTable": (TransitionTable.concatenate(data["tables"]), "environment"),
             "mapping of tables": (dict(zip(LABELS, data["tables"])), "environment")}
    for name, (source, environment) in cases.items():
        result = call(source, environment=environment, **opts)
        assert result.notes[-1].startswith("read from "), name
        assert comparable(result) == expected, name


def test_replay_buffers_are_tables_of_icp(data):
    """Mutation: leaving the D4RL kind out of the registry (``register_rl_kinds``) fails."""
    buffers = {t.environment_labels[0]: {
        "observations": t.observations, "actions": t.actions, "rewards": t.rewards,
        "next_observations": t.next_observations} for t in data["tables"]}
    opts = {"target": "reward", "environment": "environment", "predictors": PREDICTORS}
    converted = TransitionTable.concatenate([from_d4rl(b, environment=k)
                                             for k, b in buffers.items()])
    assert comparable(icp_rl.icp(buffers, **opts)) == comparable(
        icp_rl.icp(converted.to_dataframe(), **opts))


# -------------------------------------------------------------- the RL entry points
def rl_cases(data) -> dict:
    return {"files with their labels": (data["files"], None),
            "files without labels": (data["bare"], None),
            "Hive dataset": (hive_dataset(data), TransitionLayout(environment="env")),
            "Hive directory": (data["hive"], TransitionLayout(environment="env")),
            "renamed column, frame": (data["renamed"], SITE),
            "renamed column, file": (str(data["root"] / "site.parquet"), SITE)}


def test_select_causal_state_reads_every_case_as_the_single_frame(data):
    """Mutation: ``misa_data`` passing no ``layout`` to ``stream_transitions`` fails on the
    Hive and renamed cases."""
    expected = comparable(icp_rl.select_causal_state(data["frame"]))
    assert icp_rl.select_causal_state(data["frame"]).state_names == ("x1", "x2")
    for name, (source, layout) in rl_cases(data).items():
        result = icp_rl.select_causal_state(source, layout=layout)
        assert comparable(result) == expected, name
        assert result.accounting["read"] == len(data["frame"]), name


def test_model_irrelevance_test_reads_every_case_as_the_single_frame(data):
    """Mutation: ``model_irrelevance_test`` loading every source into a table (the old
    ``as_environment_table`` path, which also refused Parquet paths) fails."""
    for state in ([0, 1], ["x1"]):
        expected = comparable(icp_rl.model_irrelevance_test(data["frame"], state))
        for name, (source, layout) in rl_cases(data).items():
            result = icp_rl.model_irrelevance_test(source, state, layout=layout)
            assert comparable(result) == expected, (name, state)
    one_file = icp_rl.model_irrelevance_test(str(data["root"] / "all.parquet"), [0, 1])
    assert comparable(one_file) == comparable(
        icp_rl.model_irrelevance_test(data["frame"], [0, 1]))
    # and it agrees with the in-memory tables' test (computed from the rows) to rounding
    rows = icp_rl.model_irrelevance_test(data["tables"], [0, 1])
    assert one_file.pvalue == pytest.approx(rows.pvalue, rel=1e-8)
    with pytest.raises(ValueError, match="needs the rows in memory"):
        icp_rl.model_irrelevance_test(data["files"], [0, 1], model="nonlinear")


def test_renamed_layout_columns_on_both_rl_entry_points(data):
    """Mutation: ``load_transitions`` or ``stream_transitions`` reading the default layout
    instead of ``layout`` fails."""
    layout = TransitionLayout(obs_prefix="s_", next_prefix="s1_", action_prefix="u_",
                              reward="r", environment="site")
    names = {f"obs_{v}": f"s_{v}" for v in ("x1", "x2", "x3")}
    names.update({f"next_obs_{v}": f"s1_{v}" for v in ("x1", "x2", "x3")})
    names.update({"action_a1": "u_a1", "reward": "r"})
    frame = data["renamed"].rename(columns=names)
    assert comparable(icp_rl.select_causal_state(frame, layout=layout)) == comparable(
        icp_rl.select_causal_state(data["frame"]))
    assert comparable(icp_rl.model_irrelevance_test(frame, [0, 1], layout=layout)) == \
        comparable(icp_rl.model_irrelevance_test(data["frame"], [0, 1]))
    # the options that need the rows load them in the layout too
    assert comparable(icp_rl.select_causal_state(frame, layout=layout, every=2)) == \
        comparable(icp_rl.select_causal_state(data["frame"], every=2))


# --------------------------------------------------------------------- the CLI
def run(argv, capsys) -> tuple[int, str]:
    code = main(argv)
    return code, capsys.readouterr().err


def test_the_cli_reads_one_table_per_environment(data, capsys):
    """Mutation: ``table_members`` labelling the tables by position (or the command line
    refusing several tables again) fails."""
    root = data["root"]
    out = {}
    for name, argv in {
            "one file": [str(root / "all.parquet"), "--env", "environment"],
            "files": list(data["files"].values()),
            "bare files": list(data["bare"].values()),
            "labelled": [*data["bare"].values(), *sum((["--env-label", k] for k in LABELS),
                                                      [])],
            "renamed": [str(root / "site.parquet"), "--env", "site"]}.items():
        path = root / f"state-{name}.json"
        code, err = run(["select-state", *argv, "--quiet", "--json", str(path)], capsys)
        assert code == 0, (name, err)
        out[name] = comparable(json.loads(path.read_text()))
    assert all(v == out["one file"] for v in out.values()), out.keys()
    for name, argv in {"one file": [str(root / "all.parquet")],
                       "files": list(data["files"].values())}.items():
        path = root / f"icp-{name}.json"
        code, err = run(["icp", *argv, "--target", "next_obs_x2", "--env", "environment",
                         "--predictors", *PREDICTORS, "--quiet", "--json", str(path)], capsys)
        assert code == 0, (name, err)
        out[f"icp {name}"] = comparable(json.loads(path.read_text()))
    assert out["icp files"] == out["icp one file"]


# ------------------------------------------------------------- the same errors
def entry_points(source):
    """Each entry point called on ``source``."""
    return {
        "icp": lambda: icp_rl.icp(source, target="reward", environment="environment"),
        "invariant_ancestry_search": lambda: icp_rl.invariant_ancestry_search(
            source, target="reward", environment="environment"),
        "select_causal_state": lambda: icp_rl.select_causal_state(source),
        "model_irrelevance_test": lambda: icp_rl.model_irrelevance_test(source, [0]),
    }


@pytest.mark.parametrize("bad", ["csv path", "array", "mapping with a list"])
def test_the_same_unsupported_input_is_the_same_type_error_everywhere(data, bad, tmp_path):
    """Mutation: ``select_causal_state`` or ``model_irrelevance_test`` sniffing inputs of
    their own again (e.g. 'a single buffer needs environments=' for an array) fails."""
    csv = tmp_path / "data.csv"
    data["frame"].to_csv(csv)
    source = {"csv path": str(csv), "array": np.zeros((5, 3)),
              "mapping with a list": {"g8": data["files"]["g8"], "g9": [1.0]}}[bad]
    messages = {}
    for name, call in entry_points(source).items():
        with pytest.raises(TypeError) as info:
            call()
        messages[name] = str(info.value)
    assert len(set(messages.values())) == 1, messages
    assert next(iter(messages.values())).startswith("cannot read a table from a ")
    assert "icp_rl.rl.TransitionTable" in messages["icp"]  # the RL kinds are listed


def test_a_file_whose_labels_differ_from_its_key_is_refused_everywhere(data, capsys):
    """Mutation: ``check_member_labels`` accepting any label (relabelling the rows by the
    key) fails."""
    swapped = dict(zip(("g9", "g8", "h1"), data["files"].values()))
    messages = {}
    for name, call in entry_points(swapped).items():
        with pytest.raises(ValueError, match="mapping member 'g9' .* rows labelled 'g8'") \
                as info:
            call()
        messages[name] = str(info.value)
    assert len(set(messages.values())) == 1, messages
    labels = sum((["--env-label", k] for k in swapped), [])
    code, err = run(["select-state", *data["files"].values(), *labels, "--quiet"], capsys)
    assert code == 2 and messages["icp"].splitlines()[0] in err
    # a TransitionTable of the mapping takes its key (an object in memory, as documented)
    tables = dict(zip(("a", "b", "c"), data["tables"]))
    assert icp_rl.select_causal_state(tables).environments == ("a", "b", "c")
