"""exo_gym: a virtual-control testbed for rehabilitation exoskeletons (MuJoCo + Gymnasium).

``import exo_gym`` registers the environments under the Gymnasium namespace ``exo_gym``.
"""

from exo_gym.registry import ENV_SPECS, register_all

__version__ = "0.1.0"

register_all()

__all__ = ["ENV_SPECS", "__version__"]
