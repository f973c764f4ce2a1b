"""Neural MISA (Algorithm 2) and its baselines, on a tiny linear block MDP."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from icp_rl.abstractions.neural import (  # noqa: E402
    IRMModel,
    MISAConfig,
    NeuralMISA,
    PooledModel,
    SingleEnvironmentMISA,
)
from icp_rl.rl import TransitionTable  # noqa: E402

SMALL = MISAConfig(z_dim=4, h_dim=2, layer_norm=False, hidden_sizes=(32, 32),
                   dynamics_hidden=(32, 32), classifier_hidden=(16,), batch_size=32,
                   reconstruction_weight=1.0, alpha_C=1.0, device="cpu")
TINY = SMALL.with_updates(hidden_sizes=(8,), dynamics_hidden=(8,), classifier_hidden=(4,),
                          batch_size=8)


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def toy_tables(n: int = 300, seed: int = 0, means: tuple[float, ...] = (2.0, -2.0),
               d: int = 6) -> list[TransitionTable]:
    """A linear block MDP: an invariant state ``s`` (driven by the action, causes the
    reward) and a distractor ``eta`` whose mean differs per environment, mixed linearly into
    ``d`` observed dimensions."""
    rng = np.random.default_rng(seed)
    A = np.array([[0.9, 0.2], [-0.2, 0.9]])
    B = np.array([[0.5], [0.3]])
    M = np.random.default_rng(123).normal(size=(d, 4)) / 2
    tables = []
    for e, mu in enumerate(means):
        s, eta = rng.normal(size=(n, 2)), mu + rng.normal(size=(n, 2))
        a = rng.normal(size=(n, 1))
        s2 = s @ A.T + a @ B.T + 0.05 * rng.normal(size=(n, 2))
        eta2 = 0.7 * eta + 0.3 * mu + 0.05 * rng.normal(size=(n, 2))
        x, x2 = np.hstack([s, eta]) @ M.T, np.hstack([s2, eta2]) @ M.T
        reward = s2[:, 0] - 0.5 * s2[:, 1]
        tables.append(TransitionTable(x, a, reward, x2, environment=f"env{e}"))
    return tables


def image_tables(shape=(3, 16, 16), n=24, seed=0) -> list[TransitionTable]:
    rng = np.random.default_rng(seed)
    d = math.prod(shape)
    return [TransitionTable(rng.random((n, d)), rng.normal(size=(n, 2)), rng.normal(size=n),
                            rng.random((n, d)), environment=e) for e in ("a", "b")]


@pytest.fixture(scope="module")
def fits():
    """One fit with the adversarial entropy term and one without, 300 steps each."""
    out = {}
    for alpha_c in (0.0, 1.0):
        model = NeuralMISA(6, 1, 2, SMALL.with_updates(alpha_C=alpha_c))
        out[alpha_c] = model, model.fit(toy_tables(), 300, seed=0, progress=False,
                                        log_every=10)
    return out


def _start_end(values):
    return np.mean(values[:3]), np.mean(values[-3:])


def test_every_loss_term_decreases(fits):
    _, history = fits[1.0]
    for key in ("dynamics", "reward", "reconstruction", "env_dynamics", "total"):
        start, end = _start_end(history[key])
        assert end < 0.5 * start, (key, start, end)
    start, end = _start_end(history["latent"])  # starts small: z starts near 0
    assert end < 0.8 * start
    _, history = fits[0.0]  # the classifier learns when phi does not fight it
    start, end = _start_end(history["classifier"])
    assert end < 0.5 * start


def test_adversary_raises_classifier_entropy(fits):
    from sklearn.linear_model import LogisticRegression

    tables = toy_tables()
    labels = np.repeat([0, 1], 300)
    entropy, accuracy = {}, {}
    for alpha_c, (model, history) in fits.items():
        entropy[alpha_c] = np.mean(history["entropy"][-5:])
        z = np.vstack([model.encode(t.observations) for t in tables])
        accuracy[alpha_c] = LogisticRegression().fit(z, labels).score(z, labels)
    assert entropy[1.0] > entropy[0.0] + 0.2
    assert entropy[1.0] > 0.9 * math.log(2)
    assert accuracy[0.0] > 0.9 and accuracy[1.0] < accuracy[0.0] - 0.1


def test_history_is_json_and_aligned(fits):
    _, history = fits[1.0]
    assert history["step"] == list(range(10, 301, 10))
    assert {len(v) for v in history.values()} == {30}
    assert json.loads(json.dumps(history)) == history
    assert {"entropy", "classifier", "dynamics", "reward"} <= set(history)


def test_model_error_and_evaluate(fits):
    model, _ = fits[1.0]
    tables = toy_tables(seed=1)
    result = model.evaluate(tables)
    assert set(result) == {"latent", "reward", "model_error", "next_observation"}
    assert result["model_error"] == pytest.approx(result["latent"] + result["reward"])
    assert model.model_error(tables) == result["model_error"]
    assert model.environment_labels == [0, 1]  # a sequence of tables: labels 0, 1, ...
    (unseen,) = toy_tables(seed=2, means=(5.0,))  # a single table keeps its label "env0"
    result = model.evaluate(unseen)  # no psi for an unseen environment: no decoding
    assert "next_observation" not in result and np.isfinite(result["model_error"])


def test_encode_shapes_vector(fits):
    model, _ = fits[1.0]
    table = toy_tables(n=7)[0]
    assert model.encode(table.observations).shape == (7, 4)
    assert model.encode(table).shape == (7, 4)
    assert model.encode(np.zeros((0, 6))).shape == (0, 4)
    with pytest.raises(ValueError, match="observations must have shape"):
        model.encode(np.zeros((3, 5)))


def test_encode_shapes_images():
    cfg = TINY.with_updates(z_dim=5, h_dim=3, encoder="auto", conv_channels=8, batch_size=4)
    model = NeuralMISA((3, 16, 16), 2, 2, cfg)
    assert model.network.kind == "conv"
    tables = image_tables()
    history = model.fit(tables, 3, seed=0, progress=False)
    assert len(history["dynamics"]) == 3
    x = tables[0].observations
    z = model.encode(x)
    assert z.shape == (24, 5)
    np.testing.assert_array_equal(model.encode(x.reshape(24, 3, 16, 16)), z)
    assert "next_observation" in model.evaluate(tables)
    for shape in [(1, 17, 20), (3, 32, 32), (3, 64, 64)]:  # decoder mirrors the encoder
        net = NeuralMISA(shape, 1, 2, cfg).network
        out = net.decoder(torch.zeros(2, 8))
        assert out.shape == (2, math.prod(shape))
    with pytest.raises(ValueError, match="too small"):
        NeuralMISA((3, 8, 8), 1, 2, cfg)


def test_save_load_round_trip(tmp_path):
    tables = toy_tables(n=40)
    for cls in (NeuralMISA, SingleEnvironmentMISA, PooledModel, IRMModel):
        model = cls(6, 1, 2, TINY)
        model.fit(tables, 5, seed=0, progress=False)
        path = tmp_path / f"{cls.__name__}.pt"
        model.save(path)
        payload = torch.load(path, weights_only=True)
        json.dumps({k: v for k, v in payload.items() if k != "state_dict"})
        loaded = cls.load(path)
        assert type(loaded) is cls and loaded.config == model.config
        assert loaded.environment_labels == model.environment_labels
        np.testing.assert_array_equal(loaded.encode(tables[1].observations),
                                      model.encode(tables[1].observations))
        assert loaded.evaluate(tables) == model.evaluate(tables)
    assert type(NeuralMISA.load(tmp_path / "SingleEnvironmentMISA.pt")) is \
        SingleEnvironmentMISA
    with pytest.raises(ValueError, match="pooled"):
        NeuralMISA.load(tmp_path / "PooledModel.pt")


def test_same_seed_same_losses():
    tables = toy_tables(n=60)

    def run(seed):
        model = NeuralMISA(6, 1, 2, TINY)
        return model.fit(tables, 20, seed=seed, progress=False), model.encode(
            tables[0].observations)

    (h1, z1), (h2, z2), (h3, _) = run(3), run(3), run(4)
    assert h1 == h2
    np.testing.assert_array_equal(z1, z2)
    assert h1["total"] != h3["total"]


def test_baselines_through_the_interface():
    tables = TransitionTable.concatenate(toy_tables(n=80))
    cfg = SMALL.with_updates(reconstruction_weight=0.0)
    for model in (SingleEnvironmentMISA(6, 1, config=cfg, environment="env1"),
                  PooledModel(6, 1, 2, cfg),
                  IRMModel(6, 1, 2, cfg.with_updates(irm_weight=2.0, irm_anneal_steps=50))):
        history = model.fit(tables, 200, seed=0, progress=False, log_every=10)
        for key in ("dynamics", "reward", "total"):
            start, end = _start_end(history[key])
            assert end < 0.8 * start, (type(model).__name__, key, start, end)
        assert model.encode(tables.observations).shape == (160, 4)
        assert np.isfinite(model.model_error(tables))
        assert "next_observation" in model.evaluate(tables)
    assert model.steps_trained == 200 and len(history["penalty"]) == 20
    single = SingleEnvironmentMISA(6, 1, config=TINY)  # default: the first environment
    single.fit(tables, 1, seed=0, progress=False)
    assert single.environment_labels == ["env0"] and single.environment == "env0"


def test_data_forms_and_environment_indices():
    t0, t1 = toy_tables(n=30)
    model = NeuralMISA(6, 1, 2, TINY)
    model.fit({"b": t1, "a": t0}, 2, seed=0, progress=False)
    assert model.environment_labels == ["b", "a"]
    model = NeuralMISA(6, 1, 2, TINY)
    model.fit(TransitionTable.concatenate([t1, t0]), 2, seed=0, progress=False)
    assert model.environment_labels == ["env1", "env0"]
    model.fit(t0, 2, seed=1, progress=False)  # continues training, same indices
    assert model.steps_trained == 4 and model.environment_labels == ["env1", "env0"]
    with pytest.raises(ValueError, match="already holds 2 environments"):
        model.fit({"third": t0}, 1, seed=0, progress=False)
    with pytest.raises(ValueError, match="columns"):
        NeuralMISA(5, 1, 2, TINY).fit([t0], 1, seed=0, progress=False)


def test_config_validation_and_terms_switch_off():
    with pytest.raises(ValueError, match="encoder"):
        MISAConfig(encoder="resnet")
    with pytest.raises(ValueError, match="alpha_C"):
        MISAConfig(alpha_C=-1.0)
    cfg = TINY.with_updates(alpha_R=0.0, latent_weight=0.0, reconstruction_weight=0.0)
    history = NeuralMISA(6, 1, 2, cfg).fit(toy_tables(n=30), 2, seed=0, progress=False)
    assert "reward" not in history and "latent" not in history and "dynamics" in history


HIDE_TORCH = """
import importlib.machinery, sys
class Hide(importlib.machinery.PathFinder):
    @classmethod
    def find_spec(cls, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            return None
        return importlib.machinery.PathFinder.find_spec(name, path, target)
sys.meta_path[:] = [Hide if f is importlib.machinery.PathFinder else f for f in sys.meta_path]
"""
NONE_TORCH = """
import sys
import icp_rl  # first: scipy.stats breaks on import when sys.modules['torch'] is None
sys.modules['torch'] = None
"""
TRY_NEURAL = """
import icp_rl
import icp_rl.abstractions
assert 'torch' not in sys.modules or sys.modules['torch'] is None, 'icp_rl imports torch'
try:
    import icp_rl.abstractions.neural
except ImportError as exc:
    print('IMPORT-ERROR', exc)
"""


@pytest.mark.parametrize("hide", [HIDE_TORCH, NONE_TORCH], ids=["not-installed", "none"])
def test_import_without_torch(hide):
    out = subprocess.run([sys.executable, "-c", hide + TRY_NEURAL], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "IMPORT-ERROR" in out.stdout and "pip install icp_rl[neural]" in out.stdout


# ------------------------------------------------- data preparation, threads, training API
def test_fit_prepares_the_data_once(monkeypatch):
    from icp_rl.abstractions.neural import PreparedData, training

    calls = []
    real = training.split_environments
    monkeypatch.setattr(training, "split_environments",
                        lambda data: calls.append(1) or real(data))
    table = TransitionTable.concatenate(toy_tables(n=40))
    model = NeuralMISA(6, 1, 2, TINY)
    first = model.fit(table, 3, seed=0, progress=False)
    model.fit(table, 3, seed=1, progress=False)
    assert len(calls) == 1  # the second call reuses the converted tensors
    prepared = NeuralMISA(6, 1, 2, TINY).prepare(table)
    assert isinstance(prepared, PreparedData) and prepared.n_transitions == 80
    other = NeuralMISA(6, 1, 2, TINY)
    other.prepare(table)
    assert other.fit(other.prepare(table), 3, seed=0, progress=False) == first
    with pytest.raises(ValueError, match="PreparedData"):
        NeuralMISA(6, 1, 2, TINY).fit(PreparedData(prepared.environments[::-1],
                                                   prepared.labels[::-1],
                                                   prepared.statistics), 1, seed=0,
                                      progress=False)


def test_thread_count_from_config():
    seen = []
    before = torch.get_num_threads()
    for threads in (2, "auto"):
        model = NeuralMISA(6, 1, 2, TINY.with_updates(num_threads=threads))
        model.fit(toy_tables(n=20), 2, seed=0, progress=False,
                  callback=lambda record: seen.append(torch.get_num_threads()))
        assert torch.get_num_threads() == before  # restored
    assert seen == [2, 2, 1, 1]  # "auto": one thread for a small network
    with pytest.raises(ValueError, match="num_threads"):
        MISAConfig(num_threads=0)


def test_validation_split_and_history():
    model = NeuralMISA(6, 1, 2, SMALL)
    history = model.fit(toy_tables(), 100, seed=0, progress=False, log_every=10,
                        validation=0.25)
    assert {"val_total", "val_dynamics", "val_reward", "val_reconstruction"} <= set(history)
    assert len(history["val_total"]) == len(history["step"]) == 10
    assert history["val_total"][-1] < 0.7 * history["val_total"][0]
    # explicit validation data from the training environments; unknown ones are refused
    held = toy_tables(n=50, seed=5)
    history = model.fit(toy_tables(), 10, seed=1, progress=False, log_every=5,
                        validation=held)
    assert len(history["val_total"]) == 2
    with pytest.raises(ValueError, match="not one of the training environments"):
        model.fit(toy_tables(), 1, seed=0, progress=False,
                  validation={"elsewhere": held[0]})
    with pytest.raises(ValueError, match="needs validation"):
        model.fit(toy_tables(), 1, seed=0, progress=False, patience=3)


def test_early_stopping_restores_the_best_parameters(monkeypatch):
    model = NeuralMISA(6, 1, 2, TINY)
    totals = iter([1.0, 0.5, 0.7, 0.6, 0.9, 0.1, 0.1])
    monkeypatch.setattr(model, "_validation_terms", lambda data: {"total": next(totals)})
    states = []
    history = model.fit(toy_tables(n=40), 50, seed=0, progress=False, log_every=2,
                        validation=0.2, patience=3,
                        callback=lambda r: states.append(
                            {k: v.clone() for k, v in model.network.state_dict().items()}))
    # best 0.5 at the 2nd record (step 4); no improvement at records 3-5: stop at step 10
    assert history["step"] == [2, 4, 6, 8, 10] and history["stopped_early"] == [10]
    assert model.steps_trained == 10
    for k, v in model.network.state_dict().items():
        assert torch.equal(v, states[1][k])


def test_callback_sees_every_term_and_can_stop():
    records = []

    def callback(record):
        records.append(record)
        return record["step"] < 6

    history = NeuralMISA(6, 1, 2, TINY).fit(toy_tables(n=30), 100, seed=0, progress=False,
                                            log_every=3, callback=callback)
    assert history["stopped_early"] == [6] and [r["step"] for r in records] == [3, 6]
    assert {"dynamics", "reward", "latent", "reconstruction", "entropy", "classifier",
            "env_dynamics", "total"} <= set(records[0])
    with pytest.raises(TypeError, match="callback"):
        NeuralMISA(6, 1, 2, TINY).fit(toy_tables(n=30), 1, seed=0, progress=False,
                                      callback=3)


def test_standardisation_is_precise_far_from_zero():
    tables = toy_tables(n=100)
    shifted = [TransitionTable(t.observations + 1e8, t.actions, t.rewards,
                               t.next_observations + 1e8, environment=t.environment)
               for t in tables]
    model = NeuralMISA(6, 1, 2, TINY)
    model.fit(shifted, 1, seed=0, progress=False)
    obs = np.vstack([t.observations for t in shifted])
    np.testing.assert_allclose(model.network.obs_std.numpy(), obs.std(0), rtol=1e-4)


# ----------------------------------------------------------------- objective variants
def test_paper_objective_and_variants():
    paper = MISAConfig.paper(z_dim=3)
    assert (paper.latent_weight, paper.l1_weight, paper.adversary_input,
            paper.adversary_loss, paper.classifier_steps, paper.alpha_C_warmup) == \
        (0.0, 0.0, "z", "entropy", 1, 0)
    model = NeuralMISA(6, 1, 2, TINY.with_updates(alpha_C=2.0, alpha_C_warmup=4))
    assert [model.alpha_C_at(t) for t in (0, 1, 3, 10)] == [0.5, 1.0, 2.0, 2.0]
    for adversary, width in (("z", 4), ("z,r", 5), ("z,z'", 8), ("z,z',r", 9)):
        cfg = TINY.with_updates(adversary_input=adversary, adversary_loss="cross_entropy",
                                classifier_steps=3, l1_weight=0.1)
        model = NeuralMISA(6, 1, 2, cfg)
        assert model.network.classifier[0].in_features == width
        history = model.fit(toy_tables(n=30), 4, seed=0, progress=False)
        assert {"adversary", "l1", "classifier"} <= set(history) and "entropy" not in history
    with pytest.raises(ValueError, match="adversary_input"):
        MISAConfig(adversary_input="r")
    with pytest.raises(ValueError, match="adversary_loss"):
        MISAConfig(adversary_loss="wasserstein")


def test_l1_penalty_shrinks_z():
    size = {}
    for weight in (0.0, 3.0):
        model = NeuralMISA(6, 1, 2, SMALL.with_updates(l1_weight=weight, alpha_C=0.0))
        model.fit(toy_tables(), 200, seed=0, progress=False)
        size[weight] = np.abs(model.encode(toy_tables()[0].observations)).mean()
    assert size[3.0] < 0.5 * size[0.0]


# ------------------------------------------------------------- bad files, absurd sizes
def test_absurd_configurations_are_refused_before_allocating():
    import time

    start = time.perf_counter()
    with pytest.raises(ValueError, match="n_environments=200000.*max_environments"):
        NeuralMISA(5, 1, 200000, TINY)  # small networks, but 200,000 of them
    with pytest.raises(ValueError, match="parameters.*n_environments=1000"):
        NeuralMISA(5, 1, 1000)  # default sizes: 141 million parameters
    with pytest.raises(ValueError, match="max_parameters"):
        NeuralMISA((3, 4000, 4000), 1, 2, MISAConfig(encoder="conv", conv_layers=2))
    assert time.perf_counter() - start < 5.0


def _payload(tmp_path):
    model = NeuralMISA(6, 1, 2, TINY)
    model.fit(toy_tables(n=20), 1, seed=0, progress=False)
    path = tmp_path / "good.pt"
    model.save(path)
    return torch.load(path, weights_only=True)


def _bad_files(tmp_path):
    good = _payload(tmp_path)
    raw = (tmp_path / "good.pt").read_bytes()
    files = {"missing": None, "garbage": b"not a torch file at all",
             "empty": b"", "truncated": raw[: len(raw) // 2]}
    objects = {
        "tensor": torch.zeros(3),
        "no-format": {k: v for k, v in good.items() if k != "format"},
        "no-kind": {k: v for k, v in good.items() if k != "kind"},
        "bad-kind": dict(good, kind="resnet"),
        "bad-shape-type": dict(good, observation_shape="six"),
        "bad-config": dict(good, config=dict(good["config"], z_dim=-1)),
        "unknown-config": dict(good, config=dict(good["config"], colour="red")),
        "bad-init": dict(good, init={"n_environments": 2, "extra": 1}),
        "huge": dict(good, init={"n_environments": 200000}),
        "wrong-shapes": dict(good, state_dict={
            k: torch.zeros(v.shape[0] + 1, *v.shape[1:]) if v.ndim else v
            for k, v in good["state_dict"].items()}),
        "missing-weights": dict(good, state_dict={}),
        "nan-weights": dict(good, state_dict={k: v * float("nan") if v.is_floating_point()
                                              else v for k, v in good["state_dict"].items()}),
        "too-many-labels": dict(good, environment_labels=[0, 1, 2]),
        "steps-not-int": dict(good, steps_trained="many"),
    }
    for name, obj in objects.items():
        torch.save(obj, tmp_path / f"{name}.pt")
        files[name] = (tmp_path / f"{name}.pt").read_bytes()
    for name, content in files.items():
        if content is not None:
            (tmp_path / f"{name}.pt").write_bytes(content)
    return files


def test_load_failures_are_value_errors_naming_the_file(tmp_path):
    import time

    for name in _bad_files(tmp_path):
        path = tmp_path / f"{name}.pt"
        start = time.perf_counter()
        with pytest.raises(ValueError) as info:
            NeuralMISA.load(path)
        assert str(path) in str(info.value), name
        assert len(str(info.value)) > len(str(path)) + 20, (name, str(info.value))
        assert time.perf_counter() - start < 5.0, name
    model = NeuralMISA.load(tmp_path / "good.pt")  # the good file still loads
    assert model.fitted and model.environment_labels == [0, 1]
