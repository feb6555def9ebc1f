"""The rig interface (SPEC §10): LCM messages, the rig emulator, the serial MCU bridge."""
