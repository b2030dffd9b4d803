"""Shared test setup: OSMesa for offscreen rendering, a persistent JAX compilation cache."""
import os
import pathlib

# Before anything imports mujoco: its offscreen renderer picks the GL backend at import.
os.environ.setdefault("MUJOCO_GL", "osmesa")

import jax  # noqa: E402

_CACHE = os.environ.get("MJX_SETUP_JAX_CACHE",
                        str(pathlib.Path(__file__).resolve().parent.parent / ".jax_cache"))
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
