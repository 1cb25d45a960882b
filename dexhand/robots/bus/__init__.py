"""The servo bus: wire facts, lerobot's buses made checked, and a protocol-level emulator."""
