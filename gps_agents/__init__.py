"""gps-agents: trajectory-centric reinforcement learning as Gymnasium-native, SB3-style agents.

Agents: :class:`ILQG` (known-model iLQR/iLQG/DDP) and :class:`LQRFLM` (LQR with fitted local models).
``ALGOS`` maps the names the scripts use to classes, in the RL Zoo's style.
"""

from gps_agents.algorithms.base import TrajectoryAlgorithm
from gps_agents.algorithms.ilqg import ILQG
from gps_agents.algorithms.lqr_flm import LQRFLM
from gps_agents.linear_gaussian import LinearGaussianController
from gps_agents.policies import TVLGPolicy

__version__ = "0.1.0"

ALGOS: dict[str, type[TrajectoryAlgorithm]] = {
    "ilqg": ILQG,
    "lqr_flm": LQRFLM,
}

__all__ = ["ALGOS", "ILQG", "LQRFLM", "LinearGaussianController", "TVLGPolicy", "TrajectoryAlgorithm", "__version__"]
