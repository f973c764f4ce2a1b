"""The TorchRL adapter against real TensorDicts and a real ring replay buffer."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
tensordict = pytest.importorskip("tensordict")
torchrl_data = pytest.importorskip("torchrl.data")

from icp_rl.rl import from_torchrl  # noqa: E402


def rollout(n: int, done_every: int = 4):
    obs = torch.arange(n * 2, dtype=torch.float32).reshape(n, 2)
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[done_every - 1::done_every] = True
    nxt = tensordict.TensorDict({
        "observation": obs + 100, "reward": obs[:, :1] * 0.5, "done": done,
        "terminated": done.clone(), "truncated": torch.zeros(n, 1, dtype=torch.bool)},
        batch_size=[n])
    return tensordict.TensorDict({"observation": obs, "action": torch.ones(n, 1),
                                  "next": nxt}, batch_size=[n])


def test_real_tensordict():
    td = rollout(10)
    table = from_torchrl(td, environment="train")
    assert dict(table.accounting) == {"read": 10, "kept": 10}
    np.testing.assert_array_equal(table.observations, td["observation"].numpy())
    np.testing.assert_array_equal(table.next_observations, td["next", "observation"].numpy())
    np.testing.assert_array_equal(table.rewards, td["next", "reward"].numpy()[:, 0])
    assert table.terminated.tolist() == td["next", "terminated"].numpy()[:, 0].tolist()


@pytest.mark.parametrize("capacity, n", [(6, 4), (6, 6), (6, 10), (6, 15)])
def test_real_ring_buffer_in_chronological_order(capacity, n):
    buffer = torchrl_data.ReplayBuffer(storage=torchrl_data.LazyTensorStorage(capacity))
    buffer.extend(rollout(n))
    table = from_torchrl(buffer, environment="train")
    kept = min(n, capacity)
    expected_first = 2 * (n - kept)  # the oldest surviving step
    np.testing.assert_array_equal(table.observations[:, 0],
                                  np.arange(expected_first, 2 * n, 2, dtype=float))
    np.testing.assert_array_equal(table.next_observations - table.observations, 100.0)
    assert dict(table.accounting)["read"] == kept
