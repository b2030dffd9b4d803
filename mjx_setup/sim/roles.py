"""Which kind of policy acts in an env: the walk (default), a setup or a target policy.

The switching controller (policies/controller.py) writes it per env into `state.info["role"]`;
the env reads it where the action law differs by kind (the heading hold steers the walk only).
"""
DEFAULT, SETUP, TARGET = 0, 1, 2
ROLES = ("default", "setup", "target")
