"""Pixel observations with environment-specific backgrounds (RichObservationWrapper)."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("pygame")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from icp_rl.rl.envs import RichObservationWrapper, area_resize, background_family  # noqa: E402

COLOUR = (30, 120, 210)


def make(env_id="Pendulum-v1", **kw):
    return RichObservationWrapper(gym.make(env_id, render_mode="rgb_array"), **kw)


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
@pytest.mark.parametrize("channels_first", [True, False])
@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_shapes_and_space(env_id, channels_first, dtype):
    env = make(env_id, size=(20, 24), background=COLOUR, channels_first=channels_first,
               dtype=dtype, frame_stack=2)
    expected = (6, 20, 24) if channels_first else (20, 24, 6)
    assert env.observation_space.shape == expected
    assert env.observation_space.dtype == np.dtype(dtype)
    obs, info = env.reset(seed=0)
    assert obs.shape == expected and obs.dtype == np.dtype(dtype)
    assert env.observation_space.contains(obs)
    assert info["state"].shape == env.unwrapped.observation_space.shape
    obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    if dtype == np.float32:
        assert 0.0 <= obs.min() and obs.max() <= 1.0


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
def test_background_replaced(env_id):
    env = make(env_id, background=COLOUR, size=(32, 32))
    env.reset(seed=1)
    env.step(env.action_space.sample())
    raw = env.unwrapped.render()  # the original frame of the same state
    was_background = np.all(raw == 255, axis=-1)
    assert was_background.mean() > 0.5
    full = env.render()
    assert np.all(full[was_background] == COLOUR)
    assert np.array_equal(full[~was_background], raw[~was_background])
    # downsampled: cells made only of background pixels are exactly the colour
    obs = env.step(env.action_space.sample())[0]
    raw = env.unwrapped.render()
    cover = area_resize(np.all(raw == 255, axis=-1).astype(float), (32, 32))
    pure = cover == 1.0
    assert pure.mean() > 0.5
    assert np.all(np.moveaxis(obs, 0, -1)[pure] == COLOUR)
    # cells holding the pendulum / cart are not
    assert np.any(np.moveaxis(obs, 0, -1)[cover < 0.5] != COLOUR)


def test_backgrounds_differ_only_in_background():
    envs = background_family("Pendulum-v1", {"a": (200, 40, 40), "b": (40, 200, 40)},
                             size=(16, 16), dtype=np.float32)
    (oa, ia), (ob, ib) = envs["a"].reset(seed=3), envs["b"].reset(seed=3)
    np.testing.assert_array_equal(ia["state"], ib["state"])
    assert not np.allclose(oa, ob)
    assert envs["a"].unwrapped.environment_label == "a"
    assert envs["a"].observation_space.shape == (3, 16, 16)


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
def test_dynamics_unchanged(env_id):
    env = make(env_id, background=COLOUR, size=(16, 16))
    plain = gym.make(env_id)
    _, info = env.reset(seed=5)
    state, _ = plain.reset(seed=5)
    np.testing.assert_array_equal(info["state"], state)
    rng = np.random.default_rng(0)
    plain.action_space.seed(0)
    for _ in range(30):
        action = plain.action_space.sample()
        _, r1, te1, tr1, info = env.step(action)
        state, r2, te2, tr2, _ = plain.step(action)
        np.testing.assert_array_equal(info["state"], state)
        assert (r1, te1, tr1) == (r2, te2, tr2)
        if te1 or tr1:
            seed = int(rng.integers(1000))
            np.testing.assert_array_equal(env.reset(seed=seed)[1]["state"],
                                          plain.reset(seed=seed)[0])


def test_frame_skip_and_stack():
    env = make(background=COLOUR, size=(16, 16), frame_skip=3, frame_stack=2)
    plain = gym.make("Pendulum-v1")
    first, _ = env.reset(seed=0)
    plain.reset(seed=0)
    np.testing.assert_array_equal(first[:3], first[3:])  # the stack starts with copies
    action = np.array([1.5], dtype=np.float32)
    obs, reward, *_ = env.step(action)
    expected = sum(plain.step(action)[1] for _ in range(3))
    assert reward == pytest.approx(expected)
    np.testing.assert_array_equal(obs[:3], first[3:])  # previous frame, oldest first


def test_check_env():
    # Expected warnings: the generic "is different from the unwrapped version" (any
    # wrapper passed to check_env) and, for Pendulum, the inner env's asymmetric Box
    # action space; none about the observation space.
    for env_id in ("Pendulum-v1", "CartPole-v1"):
        for dtype in (np.uint8, np.float32):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                check_env(make(env_id, background=COLOUR, size=(16, 16), dtype=dtype))
            unexpected = [str(w.message) for w in caught
                          if "is different from the unwrapped version" not in str(w.message)
                          and "For Box action spaces" not in str(w.message)]
            assert not unexpected, unexpected


def test_area_resize_mean_preserved():
    img = np.random.default_rng(0).uniform(size=(37, 53, 3))
    out = area_resize(img, (8, 11))
    assert out.shape == (8, 11, 3)
    np.testing.assert_allclose(out.mean(axis=(0, 1)), img.mean(axis=(0, 1)))
    np.testing.assert_allclose(area_resize(img, (37, 53)), img)


def test_bad_arguments():
    with pytest.raises(ValueError, match="render_mode"):
        RichObservationWrapper(gym.make("Pendulum-v1"), background=COLOUR)
    with pytest.raises(ValueError, match="background"):
        make(background=(300, 0, 0))
    with pytest.raises(ValueError, match="size"):
        make(size=(0, 4))
    with pytest.raises(ValueError, match="dtype"):
        make(dtype=np.float64)
    with pytest.raises(ValueError, match="frame_skip"):
        make(frame_skip=0)
