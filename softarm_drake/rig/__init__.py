"""The rig interface (``docs/rig.md``): LCM messages, the rig emulator, the serial MCU bridge."""
