"""Behaviour cloning across environments (icp_rl.abstractions.neural.imitation) on small
synthetic multi-view data, and (when dm_control renders here) the camera views the imitation
benchmark uses."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from icp_rl.abstractions.neural import MISAConfig  # noqa: E402
from icp_rl.abstractions.neural.imitation import (  # noqa: E402
    IRMBehaviourCloning,
    MISABehaviourCloning,
    PooledBehaviourCloning,
    SingleEnvironmentBehaviourCloning,
    bc_config,
)
from icp_rl.rl import TransitionTable  # noqa: E402

SHAPE = (2, 9, 9)  # two 9x9 "frames": the smallest images a 2-layer conv trunk takes


def views(n: int = 160, seed: int = 0, labels=("v1", "v2", "v3")) -> dict:
    """The same latent states seen through a different random linear "camera" per view:
    x_v = s W_v + noise; the expert's action a = tanh(s1 + s2 / 2) (one dimension)."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, size=(n, 2))
    a = np.tanh(s[:, :1] + 0.5 * s[:, 1:])
    s2 = np.clip(s + 0.1 * a, -1, 1)
    out = {}
    for label in labels:
        w = rng.normal(size=(2, int(np.prod(SHAPE))))
        x, x2 = (v @ w + 0.05 * rng.normal(size=(n, w.shape[1])) for v in (s, s2))
        out[label] = TransitionTable(x, a, s[:, 0], x2, environment=np.full(n, label))
    return out


def small(cls, conv: bool = True, **kw):
    common = dict(z_dim=4, hidden_sizes=(16,), batch_size=16, num_threads=1,
                  conv_layers=2, conv_channels=4, encoder="conv" if conv else "mlp")
    if cls is MISABehaviourCloning:
        cfg = MISAConfig(h_dim=2, dynamics_hidden=(16,), classifier_hidden=(8,), **common)
        return cls(SHAPE, 1, 2, cfg, head_hidden=(16,), **kw)
    return cls(SHAPE, 1, config=bc_config(**common, **({"irm_weight": 10.0}
                                                       if cls is IRMBehaviourCloning else {})),
               head_hidden=(16,), **kw)


CLASSES = [MISABehaviourCloning, PooledBehaviourCloning, SingleEnvironmentBehaviourCloning,
           IRMBehaviourCloning]


@pytest.mark.parametrize("cls", CLASSES)
def test_shapes_and_logged_terms(cls):
    data = views(40)
    train = {k: data[k] for k in ("v1", "v2")}
    model = small(cls)
    history = model.fit(train, 3, seed=0, progress=False)
    assert len(history["action"]) == 3 and np.all(np.isfinite(history["action"]))
    assert model.predict_actions(data["v3"]).shape == (40, 1)
    assert model.encode(data["v3"].observations[:5]).shape == (5, 4)
    errors = model.action_error(data, per_environment=True)
    assert sorted(errors) == ["v1", "v2", "v3"]
    pooled = model.action_error(data)
    assert pooled == pytest.approx(np.mean(list(errors.values())))  # equal-sized views
    if cls is MISABehaviourCloning:
        # the action term is part of MISA's shared objective (misa_step's auxiliary hook)
        assert {"entropy", "dynamics", "reward", "classifier"} <= set(history)
    if cls is IRMBehaviourCloning:
        assert "penalty" in history


@pytest.mark.parametrize("cls", CLASSES)
def test_training_lowers_the_action_error(cls):
    """On the views it trains on, 150 steps at least halve the action error of the initial
    network (fixed seeds. Over seeds 0-2 of this check the initial errors were 0.21-0.52
    and the trained ones 0.002-0.12, ratio at most 0.27, so the factor 2 has a wide
    margin; on the unseen random view v3 every method stays near 0.5-0.9: random linear
    views share nothing a model could carry over, which is why no cross-view property is
    asserted here)."""
    data = views(160)
    train = {k: data[k] for k in ("v1", "v2")}
    model = small(cls)
    model.fit(train, 1, seed=0, progress=False)
    seen = {k: train[k] for k in model.environment_labels}  # the single baseline: v1 only
    before = model.action_error(seen)
    model.fit(train, 150, seed=1, progress=False)
    after = model.action_error(seen)
    assert after < 0.5 * before


def test_save_and_load_round_trip(tmp_path):
    data = views(40)
    for cls in CLASSES:
        model = small(cls)
        model.fit({k: data[k] for k in ("v1", "v2")}, 2, seed=0, progress=False)
        path = tmp_path / f"{cls.__name__}.pt"
        model.save(path)
        payload = torch.load(path, weights_only=True)  # plain tensors and values only
        assert payload["kind"] == cls._kind
        loaded = PooledBehaviourCloning.load(path) if issubclass(
            cls, PooledBehaviourCloning) else cls.load(path)
        assert type(loaded) is cls
        assert loaded.head_hidden == (16,)
        np.testing.assert_allclose(loaded.predict_actions(data["v3"]),
                                   model.predict_actions(data["v3"]), atol=1e-6)
    with pytest.raises(ValueError, match="not a MISABehaviourCloning"):
        MISABehaviourCloning.load(tmp_path / "PooledBehaviourCloning.pt")


def test_single_environment_trains_on_its_environment_only():
    data = views(40)
    model = small(SingleEnvironmentBehaviourCloning, environment="v2")
    model.fit({k: data[k] for k in ("v1", "v2")}, 2, seed=0, progress=False)
    assert model.environment_labels == ["v2"]
    with pytest.raises(ValueError, match="environment 'v9' is not in the data"):
        small(SingleEnvironmentBehaviourCloning, environment="v9").fit(
            data["v1"], 1, seed=0, progress=False)


@pytest.mark.parametrize("kw, error, match", [
    ({"head_hidden": (0,)}, ValueError, "head_hidden widths must be >= 1"),
    ({"head_hidden": "ab"}, TypeError, "head_hidden must be a sequence"),
    ({"bc_weight": 0.0}, ValueError, "bc_weight must be a finite number > 0"),
    ({"bc_weight": float("nan")}, ValueError, "bc_weight"),
])
def test_bad_head_arguments(kw, error, match):
    with pytest.raises(error, match=match):
        PooledBehaviourCloning(SHAPE, 1, config=bc_config(encoder="conv"), **kw)


def test_bc_config_switches_off_the_model_losses():
    model = small(PooledBehaviourCloning)
    history = model.fit(views(40)["v1"], 2, seed=0, progress=False)
    assert set(history) == {"step", "action", "total"}
    assert history["total"] == pytest.approx(history["action"])


def test_same_seed_same_fit():
    data = {k: v for k, v in views(40).items() if k != "v3"}
    preds = []
    for _ in range(2):
        model = small(MISABehaviourCloning)
        model.fit(data, 4, seed=3, progress=False)
        preds.append(model.predict_actions(data["v1"]))
    np.testing.assert_array_equal(*preds)


# ------------------------------------------------ the benchmark's camera views (optional)
def _camera(monkeypatch):
    """dm_control's cheetah and a 32x32 free camera, or a skip when dm_control is missing or
    cannot render off-screen here (EGL by default: Debian libegl1 + libgl1-mesa-dri)."""
    pytest.importorskip("dm_control")
    import os

    if "MUJOCO_GL" not in os.environ:
        monkeypatch.setenv("MUJOCO_GL", "egl")
    try:
        from dm_control import suite
        from dm_control.mujoco.engine import MovableCamera

        physics = suite.load("cheetah", "run", task_kwargs={"random": 0}).physics
        return physics, MovableCamera(physics, 32, 32)
    except Exception as exc:  # no EGL/OSMesa libraries: no off-screen rendering
        pytest.skip(f"dm_control cannot render off-screen here: {exc!r}")


def test_free_cameras_render_distinct_views_of_one_state(monkeypatch):
    physics, cam = _camera(monkeypatch)
    lookat = physics.named.data.subtree_com["torso"].copy()
    images = []
    for azimuth, elevation in ((60.0, -20.0), (120.0, -20.0), (90.0, -10.0), (60.0, -20.0)):
        cam.set_pose(lookat, 3.0, azimuth, elevation)
        images.append(cam.render().astype(int))
    assert images[0].shape == (32, 32, 3)
    np.testing.assert_array_equal(images[0], images[3])  # same pose, same state: same image
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.abs(images[i] - images[j]).mean() > 1.0  # the cameras see differently
