"""The policies: networks, checkpoints and loading, the switching controller over stacked roles, the
switching system and its rollouts, setup-policy construction, and export to NumPy/ONNX.

Imports artifacts and sim."""
