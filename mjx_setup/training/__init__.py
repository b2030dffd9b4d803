"""Training: walk and target policies on Brax PPO, the guided curriculum, and setup policies
(Algorithm 1) from Brax's PPO pieces.

Imports artifacts, sim and policies."""
