"""Neural model-irrelevance state abstraction (MISA; Zhang, Lyle et al. 2020, Algorithm 2)
and the baselines of the paper's rich-observation experiment. Needs PyTorch
(``pip install icp_rl[neural]``; on CPU ``pip install torch==2.13.0``); this is the only part
of ``icp_rl`` that imports torch.

* [`MISAConfig`][icp_rl.abstractions.neural.MISAConfig]: hyper-parameters and loss weights;
* [`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA]: invariant encoder ``phi``,
  per-environment encoders ``psi_e``, latent
  dynamics ``f_s`` and ``f_eta^e``, decoder, reward model and adversarial environment
  classifier, trained on ``J_D + alpha_R J_R - alpha_C H(C(phi))`` (the paper's objective,
  ``MISAConfig.paper()``) or a variant (conditional adversary, gradient reversal, L1 on z);
* [`SingleEnvironmentMISA`][icp_rl.abstractions.neural.SingleEnvironmentMISA],
  [`PooledModel`][icp_rl.abstractions.neural.PooledModel],
  [`IRMModel`][icp_rl.abstractions.neural.IRMModel]: baselines with the
  same interface (``fit``, ``encode``, ``model_error``, ``evaluate``, ``save``/``load``).

Examples
--------
>>> from icp_rl.abstractions.neural import MISAConfig, NeuralMISA
>>> model = NeuralMISA((3, 16, 16), action_dim=2, n_environments=2,
...                    config=MISAConfig(z_dim=8, h_dim=4, encoder="conv"))
>>> model.network.kind
'conv'
"""

try:
    import torch  # noqa: F401
except ImportError as exc:
    raise ImportError(
        "icp_rl.abstractions.neural needs PyTorch, which is not installed; install it with "
        "`pip install icp_rl[neural]` (CPU-only: `pip install torch==2.13.0`)"
    ) from exc

from .baselines import IRMModel, PooledModel, SingleEnvironmentMISA
from .config import MISAConfig, split_environments
from .data import PreparedData
from .misa import NeuralMISA

__all__ = ["MISAConfig", "NeuralMISA", "SingleEnvironmentMISA", "PooledModel", "IRMModel",
           "PreparedData", "split_environments"]
