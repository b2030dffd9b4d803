"""mjx_setup: a JAX/MJX port of "Learning Setup Policies" (Tidd, Hudson, Cosgun, Leitner)."""
import contextlib
import io
import os

# MuJoCo picks its OpenGL backend when first imported, and the package imports it here: the
# pictures (sim/render.py, eval.py --gif/--strip) render offscreen, through OSMesa unless the user
# chose another backend (MUJOCO_GL=egl).
os.environ.setdefault("MUJOCO_GL", "osmesa")

# mujoco-mjx 4.2.0 prints "Failed to import warp" to stdout when its optional Warp backend (a GPU
# engine, unused here) is not installed; imported once here, quietly, so stdout keeps the results.
with contextlib.redirect_stdout(io.StringIO()):
  from mujoco import mjx  # noqa: F401
