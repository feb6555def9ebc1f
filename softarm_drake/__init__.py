"""softarm_drake: simulate, plan for and control pneumatic soft arms with Drake.

Frame A (the paper's frame, Drake's world frame here): origin at the mount on
top of PEA1, z pointing down along the unbent arm, x along B4-B2, y along
B1-B3. SI units throughout (m, Pa, s, rad).
"""

from softarm_drake.arm.params import CHANNELS

__version__ = "0.1.0"
__all__ = ["CHANNELS", "__version__"]
