"""Pixel observations with an environment-specific background (rich-observation block MDPs).

[`RichObservationWrapper`][icp_rl.rl.envs.RichObservationWrapper] turns an environment that
renders RGB frames (e.g. a gymnasium classic-control task made with ``render_mode="rgb_array"``)
into one whose observation is the rendered frame, with the renderer's background (white for classic
control) replaced by an environment-specific colour and downsampled to a small image. The background
is the environment-specific, reward-irrelevant part of the observation, as in the paper's
rich-observation experiment (Zhang, Lyle et al. 2020, Sec. 6.1.2, on DeepMind Control with
random background colours); the dynamics of the wrapped environment are unchanged.
[`background_family`][icp_rl.rl.envs.background_family] builds one such environment per colour.

Rendering classic-control tasks needs pygame (``pip install pygame``); without a display set
``SDL_VIDEODRIVER=dummy`` (done here when it is unset).
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["RichObservationWrapper", "area_resize", "background_family"]

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame renders off-screen

_WRAPPER_KEYS = ("size", "channels_first", "frame_skip", "frame_stack", "dtype",
                 "render_background")


@lru_cache(maxsize=32)
def _area_edges(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell index and fraction of the ``n_out + 1`` edges ``i * n_in / n_out``."""
    edges = np.arange(n_out + 1) * (n_in / n_out)
    cell = np.minimum(np.floor(edges).astype(np.intp), n_in - 1)
    return cell, edges - cell


def _area_axis(x: np.ndarray, n_out: int, axis: int) -> np.ndarray:
    """Area-average ``x`` along ``axis`` to ``n_out`` cells: the mean of the input over
    ``[i, i + 1) * n_in / n_out``, from linear interpolation of the cumulative sum."""
    x = np.moveaxis(x, axis, 0)
    n_in = x.shape[0]
    cum = np.zeros((n_in + 1, *x.shape[1:]))
    np.cumsum(x, axis=0, out=cum[1:])
    cell, frac = _area_edges(n_in, n_out)
    frac = frac.reshape(-1, *([1] * (x.ndim - 1)))
    integral = cum[cell] * (1 - frac) + cum[cell + 1] * frac
    return np.moveaxis(np.diff(integral, axis=0) * (n_out / n_in), 0, axis)


def area_resize(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an ``(H, W, C)`` (or ``(H, W)``) image to ``size = (height, width)`` by area
    averaging (each output pixel is the overlap-weighted mean of the input pixels it covers);
    returns float64 in the input's units.

    Examples
    --------
    >>> import numpy as np
    >>> img = np.arange(16.0).reshape(4, 4)
    >>> area_resize(img, (2, 2)).tolist()
    [[2.5, 4.5], [10.5, 12.5]]
    >>> float(area_resize(img, (3, 3)).mean()) == float(img.mean())
    True
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim not in (2, 3):
        raise ValueError(f"image must have shape (H, W) or (H, W, C), got {img.shape}")
    h, w = (int(s) for s in size)
    return _area_axis(_area_axis(img, h, 0), w, 1)


def _colour(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != (3,) or arr.dtype.kind not in "iuf" or not np.all((arr >= 0) & (arr <= 255)) \
            or not np.all(arr == np.round(arr)):
        raise ValueError(f"{name} must be three integers in [0, 255], got {value!r}")
    return arr.astype(np.uint8)


class RichObservationWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Observe the rendered frame, with the background recoloured and the image downsampled.

    Each observation is made from ``env.render()``: the pixels equal to
    ``render_background`` (the renderer's background: white in classic control) are set to
    ``background``, then the frame is downsampled to ``size`` by area averaging
    ([`area_resize`][icp_rl.rl.envs.area_resize]). Anti-aliased edges of the drawn objects are
    not exactly the background colour, so they keep their (whitish) blend. The wrapped environment's
    own observation (its state) is returned as ``info["state"]``; actions, rewards, termination
    and the dynamics are those of ``env`` (with ``frame_skip`` repeats of each action).

    Parameters
    ----------
    env : gymnasium.Env
        An environment made with ``render_mode="rgb_array"`` whose ``render()`` returns an
        ``(H, W, 3)`` uint8 frame, e.g. ``gym.make("Pendulum-v1", render_mode="rgb_array")``.
    size : (int, int)
        ``(height, width)`` of the observation image (default 32x32; classic-control frames
        are squeezed when the aspect ratio differs, e.g. CartPole's 400x600).
    background : (r, g, b) or None
        Environment-specific background colour, integers in [0, 255]; None keeps the
        renderer's own background.
    channels_first : bool
        Observation shape ``(C, H, W)`` (True; what convolutional encoders in torch read) or
        ``(H, W, C)``.
    frame_skip : int
        Repeat each action this many times (stopping early when the episode ends); the
        reward is the sum of the rewards, the observation the last frame.
    frame_stack : int
        Stack the last ``frame_stack`` frames along the channel axis (``C = 3 *
        frame_stack``, oldest first), so that velocities can be read from one observation.
        After a reset the first frame fills the stack.
    dtype : numpy.uint8 or numpy.float32
        uint8 observations in [0, 255] (the default; ``Box(0, 255)``) or float32 in
        [0, 1] (``Box(0.0, 1.0)``). Downsampled values are rounded to the nearest uint8.
    render_background : (r, g, b)
        The colour of the renderer's background (default white, as in classic control).

    Attributes
    ----------
    state : numpy.ndarray or None
        The wrapped environment's latest observation (also ``info["state"]``).

    Notes
    -----
    The cost is that of rendering: classic-control renderers draw at their screen size
    (500x500 for Pendulum, 600x400 for CartPole), about 10 ms a step here with the
    recolouring and resizing. Setting the screen size before the first render, e.g.
    ``env.unwrapped.screen_dim = 96`` for Pendulum (``screen_width``/``screen_height`` for
    CartPole), makes a step about 8x cheaper; render at a few times ``size`` so that the
    area averaging still anti-aliases.

    Examples
    --------
    Any environment whose ``render()`` returns an RGB frame works (this toy one draws a
    black square on white):

    >>> import gymnasium as gym, numpy as np
    >>> class Square(gym.Env):
    ...     metadata = {"render_modes": ["rgb_array"]}
    ...     render_mode = "rgb_array"
    ...     observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    ...     action_space = gym.spaces.Discrete(2)
    ...     def reset(self, *, seed=None, options=None):
    ...         super().reset(seed=seed)
    ...         return np.zeros(1, np.float32), {}
    ...     def step(self, action):
    ...         return np.zeros(1, np.float32), 0.0, False, False, {}
    ...     def render(self):
    ...         frame = np.full((64, 64, 3), 255, np.uint8)
    ...         frame[:32, :32] = 0
    ...         return frame
    >>> env = RichObservationWrapper(Square(), size=(4, 4), background=(200, 10, 10))
    >>> obs, info = env.reset(seed=0)
    >>> env.observation_space.shape, obs.dtype, obs[:, 0, 0].tolist(), obs[:, 3, 3].tolist()
    ((3, 4, 4), dtype('uint8'), [0, 0, 0], [200, 10, 10])

    With a classic-control task (needs pygame):

    >>> env = RichObservationWrapper(gym.make("Pendulum-v1", render_mode="rgb_array"),
    ...                              background=(40, 90, 160))
    >>> env.reset(seed=0)[0].shape
    (3, 32, 32)
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        size: Sequence[int] = (32, 32),
        background: Sequence[int] | None = None,
        channels_first: bool = True,
        frame_skip: int = 1,
        frame_stack: int = 1,
        dtype: Any = np.uint8,
        render_background: Sequence[int] = (255, 255, 255),
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, size=size, background=background, channels_first=channels_first,
            frame_skip=frame_skip, frame_stack=frame_stack, dtype=dtype,
            render_background=render_background)
        gym.Wrapper.__init__(self, env)
        if env.render_mode != "rgb_array":
            raise ValueError(
                f"the environment must render RGB frames: make it with render_mode="
                f"'rgb_array' (got render_mode={env.render_mode!r})")
        self.metadata = {**env.metadata, "render_modes": ["rgb_array"]}
        size = tuple(size)
        if len(size) != 2 or any(isinstance(s, bool) or not isinstance(s, (int, np.integer))
                                 or s < 1 for s in size):
            raise ValueError(f"size must be (height, width) of positive ints, got {size!r}")
        for name, value in (("frame_skip", frame_skip), ("frame_stack", frame_stack)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.dtype(np.uint8), np.dtype(np.float32)):
            raise ValueError(f"dtype must be numpy.uint8 or numpy.float32, got {dtype!r}")
        self.size = (int(size[0]), int(size[1]))
        self.background = None if background is None else _colour("background", background)
        self.render_background = _colour("render_background", render_background)
        self.channels_first = bool(channels_first)
        self.frame_skip, self.frame_stack = int(frame_skip), int(frame_stack)
        channels = 3 * self.frame_stack
        shape = (channels, *self.size) if self.channels_first else (*self.size, channels)
        high = 255 if self.dtype == np.uint8 else 1.0
        self.observation_space = spaces.Box(0, high, shape=shape, dtype=self.dtype)
        self._frames: deque[np.ndarray] = deque(maxlen=self.frame_stack)
        self._full: np.ndarray | None = None
        self.state: np.ndarray | None = None

    # ----------------------------------------------------------------- frames
    def recolour(self, frame: np.ndarray) -> np.ndarray:
        """A copy of an ``(H, W, 3)`` frame with the background pixels set to
        ``background``."""
        frame = np.asarray(frame, dtype=np.uint8)
        if self.background is None:
            return frame.copy()
        r, g, b = self.render_background
        mask = (frame[..., 0] == r) & (frame[..., 1] == g) & (frame[..., 2] == b)
        return np.where(mask[..., None], self.background, frame)

    def _render_frame(self) -> np.ndarray:
        frame = self.env.render()
        if frame is None or np.ndim(frame) != 3 or np.shape(frame)[-1] != 3:
            raise RuntimeError(f"env.render() must return an (H, W, 3) RGB frame, got "
                               f"{None if frame is None else np.shape(frame)}")
        self._full = self.recolour(frame)
        small = area_resize(self._full, self.size)
        if self.dtype == np.uint8:
            return np.clip(np.rint(small), 0, 255).astype(np.uint8)
        return np.clip(small / 255.0, 0.0, 1.0).astype(np.float32)

    def _observation(self) -> np.ndarray:
        obs = np.concatenate(list(self._frames), axis=-1)  # (H, W, 3k), oldest first
        return np.ascontiguousarray(np.moveaxis(obs, -1, 0)) if self.channels_first else obs

    # -------------------------------------------------------------------- API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset ``env`` and return the first image (the stack filled with it)."""
        state, info = self.env.reset(seed=seed, options=options)
        self.state = state
        frame = self._render_frame()
        self._frames.clear()
        self._frames.extend([frame] * self.frame_stack)
        return self._observation(), {**info, "state": state}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` ``frame_skip`` times; the reward is the sum over the repeats."""
        total = 0.0
        terminated = truncated = False
        info: dict[str, Any] = {}
        for _ in range(self.frame_skip):
            state, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        self.state = state
        self._frames.append(self._render_frame())
        return self._observation(), total, terminated, truncated, {**info, "state": state}

    def render(self) -> np.ndarray | None:
        """The latest full-resolution frame, with the background recoloured."""
        return None if self._full is None else self._full.copy()


def background_family(env_id: str, colours: Mapping[Any, Sequence[int]], **kw: Any
                      ) -> dict[Any, RichObservationWrapper]:
    """One [`RichObservationWrapper`][icp_rl.rl.envs.RichObservationWrapper] environment per
    background colour.

    Parameters
    ----------
    env_id : str
        A gymnasium id, made with ``render_mode="rgb_array"`` (e.g. "Pendulum-v1").
    colours : mapping label -> (r, g, b)
    **kw
        ``size``, ``channels_first``, ``frame_skip``, ``frame_stack``, ``dtype`` and
        ``render_background`` go to the wrapper, everything else to ``gymnasium.make``
        (``g=...``, ``max_episode_steps=...``).

    Returns
    -------
    dict label -> env
        The unwrapped environments get ``environment_label``.

    Examples
    --------
    >>> envs = background_family("Pendulum-v1", {"red": (200, 30, 30), "blue": (30, 30, 200)},
    ...                          size=(16, 16))
    >>> envs["red"].observation_space.shape
    (3, 16, 16)
    """
    if not colours:
        raise ValueError("colours must hold at least one label -> (r, g, b)")
    wrapper_kw = {k: kw.pop(k) for k in _WRAPPER_KEYS if k in kw}
    out = {}
    for label, colour in colours.items():
        env = gym.make(env_id, render_mode="rgb_array", **kw)
        env.unwrapped.environment_label = label  # type: ignore[attr-defined]
        out[label] = RichObservationWrapper(env, background=colour, **wrapper_kw)
    return out
