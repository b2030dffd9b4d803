"""The simulation: the biped and its terrain in MJCF, MJX physics, the depth camera, the oracle, and
the RL env (rewards, expert motions, assistance, start states) with batched rollouts of it.

Imports only `mjx_setup.artifacts` (and paths) from the package."""
