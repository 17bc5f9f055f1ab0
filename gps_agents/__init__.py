"""gps-agents: trajectory-centric reinforcement learning as Gymnasium-native, SB3-style agents.

Agents: :class:`ILQG` (known-model iLQR/iLQG/DDP), :class:`LQRFLM` (LQR with fitted local models),
:class:`PI2` (model-free path-integral updates), :class:`PILQR` (both combined), :class:`MDGPS` (a neural-network
policy taught by any of the three local updates) and :class:`GPS` (the network and LQR-FLM controllers made to agree
through dual variables: Levine & Abbeel 2014, or BADMM).
``ALGOS`` maps the names the scripts use to classes, in the RL Zoo's style.
"""

from gps_agents.algorithms.base import TrajectoryAlgorithm
from gps_agents.algorithms.gps import GPS
from gps_agents.algorithms.ilqg import ILQG
from gps_agents.algorithms.lqr_flm import LQRFLM
from gps_agents.algorithms.mdgps import MDGPS
from gps_agents.algorithms.pi2 import PI2
from gps_agents.algorithms.pilqr import PILQR
from gps_agents.linear_gaussian import LinearGaussianController
from gps_agents.policies import TVLGPolicy
from gps_agents.policy_net import GaussianMLPPolicy

__version__ = "0.1.0"

ALGOS: dict[str, type[TrajectoryAlgorithm]] = {
    "gps": GPS,
    "ilqg": ILQG,
    "lqr_flm": LQRFLM,
    "mdgps": MDGPS,
    "pi2": PI2,
    "pilqr": PILQR,
}

__all__ = ["ALGOS", "GPS", "ILQG", "LQRFLM", "MDGPS", "PI2", "PILQR", "GaussianMLPPolicy", "LinearGaussianController",
           "TVLGPolicy", "TrajectoryAlgorithm", "__version__"]
