"""Old path of the random SCM generators (now in
``icp_rl.causal.scm.generators``; also exported by
[`icp_rl.causal.scm`][icp_rl.causal.scm]), kept so that existing imports work."""

from .scm.generators import random_environments, random_interventions, random_scm

__all__ = ["random_environments", "random_interventions", "random_scm"]
