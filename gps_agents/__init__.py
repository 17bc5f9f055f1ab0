"""gps-agents: trajectory-centric reinforcement learning as Gymnasium-native, SB3-style agents.

Agents: :class:`ILQG` (known-model iLQR/iLQG/DDP). ``ALGOS`` maps the names the scripts use to classes,
in the RL Zoo's style.
"""

from gps_agents.algorithms.base import TrajectoryAlgorithm
from gps_agents.algorithms.ilqg import ILQG
from gps_agents.linear_gaussian import LinearGaussianController
from gps_agents.policies import TVLGPolicy

__version__ = "0.1.0"

ALGOS: dict[str, type[TrajectoryAlgorithm]] = {
    "ilqg": ILQG,
}

__all__ = ["ALGOS", "ILQG", "LinearGaussianController", "TVLGPolicy", "TrajectoryAlgorithm", "__version__"]
