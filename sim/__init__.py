"""The Warp shake simulator: labels grasps by closing the fingers and shaking, one environment per grasp.

Warp loads only when :func:`shake` runs. Imports ``labels`` only.
"""

from sim.agreement import Agreement, agreement
from sim.config import ShakeConfig
from sim.host import FLOAT_QUALITY_KEYS, QUALITY_KEYS, SOURCE, shake

__all__ = ["ShakeConfig", "shake", "SOURCE", "QUALITY_KEYS", "FLOAT_QUALITY_KEYS", "Agreement", "agreement"]
