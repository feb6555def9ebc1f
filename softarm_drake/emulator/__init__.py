"""The rig emulator: the simulated station behind the rig's LCM channels, in its
own process (``python -m softarm_drake.rig_emulator``, ``docs/rig.md``)."""
