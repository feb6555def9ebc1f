"""softarm_drake: simulate, plan for and control pneumatic soft arms with Drake,
then run the same controller on the rig.

Frame A (the paper's frame, Drake's world frame here): origin at the mount on
top of PEA1, z pointing down along the unbent arm, x along B4-B2, y along
B1-B3. SI units throughout (m, Pa, s, rad). The package's layers and where
each capability lives: ``docs/architecture.md``.
"""

__version__ = "0.2.0"
