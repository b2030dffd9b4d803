"""A training run's logs: CSV rows (evaluations and training episodes), TensorBoard scalars, the
progress bar with steps/s, and the learning-curve PNG drawn from the CSVs."""
from __future__ import annotations

import csv
import math
import pathlib

import jax


EVAL_CSV, TRAINING_CSV = "metrics.csv", "training.csv"


# Progress-bar fields (name, logged key, format) of eval and training rows, where a run logs them.
BAR_EVAL = (("eval_reward", "eval/episode_reward", "{:.1f}"),
            ("eval_success", "eval/episode_success", "{:.2f}"))


BAR_TRAINING = (("steps_per_s", "episode/sps", "{:,.0f}"),
                ("reward", "episode/sum_reward", "{:.1f}"),
                ("reward", "episode/setup_reward", "{:.3f}"),
                ("success", "episode/success", "{:.2f}"),
                ("assist", "episode/assist_per_step", "{:.2f}"),
                ("difficulty", "episode/difficulty_per_step", "{:.2f}"))


class RunLogger:
  """CSV + TensorBoard + tqdm progress bar; the curve PNG is drawn from the CSVs.

  Brax reports two kinds of rows: evaluations (keys "eval/...", the unassisted eval env) go to
  metrics.csv, training-episode means (keys "episode/...", with the assistance level) to
  training.csv.
  """

  def __init__(self, out: pathlib.Path, total_steps: int, start_step: int, show_bar: bool = True):
    from tensorboardX import SummaryWriter
    from tqdm import tqdm
    self.out = out
    self.writer = SummaryWriter(str(out / "tb"))
    self.bar = tqdm(total=total_steps, initial=start_step, unit="step", dynamic_ncols=True,
                    disable=not show_bar)
    self.postfix = {}

  def log(self, step: int, metrics: dict, wall: float):
    row = {"step": step, "wall_s": round(wall, 1)}
    row.update({k: float(v) for k, v in metrics.items() if jax.numpy.ndim(v) == 0})
    is_eval = any(k.startswith("eval/") for k in row)
    csv_path = self.out / (EVAL_CSV if is_eval else TRAINING_CSV)
    append_csv(csv_path, row)
    for k, v in row.items():
      if k != "step":
        self.writer.add_scalar(k, v, step)
    shown = (BAR_EVAL if is_eval else BAR_TRAINING)
    self.postfix.update({name: fmt.format(row[key]) for name, key, fmt in shown if key in row})
    self.bar.update(step - self.bar.n)
    self.bar.set_postfix(self.postfix)

  def close(self):
    self.bar.close()
    self.writer.close()
    plot_curves(self.out, self.out / "learning_curve.png")


def append_csv(path: pathlib.Path, row: dict) -> None:
  """Appends `row` under its own columns. Brax's key sets vary between rows (the first eval has no
  eval/walltime, a training row without finished episodes has no episode metrics), so a row with
  new keys rewrites the file (atomically) with the wider header; missing values stay empty."""
  rows, fields = [], []
  if path.exists():
    with path.open(newline="") as f:
      reader = csv.DictReader(f)
      fields, rows = list(reader.fieldnames or []), list(reader)
  new_keys = [k for k in row if k not in fields]
  if rows and not new_keys:
    with path.open("a", newline="") as f:
      csv.DictWriter(f, fieldnames=fields).writerow(row)
    return
  tmp = path.with_name(f".{path.name}.tmp")
  with tmp.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=fields + new_keys)
    writer.writeheader()
    writer.writerows(rows + [row])
  tmp.replace(path)


def truncate_csv(path: pathlib.Path, max_step: int) -> None:
  """Drops the rows of a log CSV whose step is beyond `max_step` (atomically)."""
  if not path.exists():
    return
  with path.open(newline="") as f:
    reader = csv.DictReader(f)
    fields, rows = list(reader.fieldnames or []), list(reader)
  tmp = path.with_name(f".{path.name}.tmp")
  with tmp.open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=fields)
    writer.writeheader()
    writer.writerows(r for r in rows if float(r["step"]) <= max_step)
  tmp.replace(path)


CURVES = ((EVAL_CSV, "eval/episode_reward", "eval reward (unassisted)"),
          (EVAL_CSV, "eval/episode_success", "eval success (unassisted)"),
          (EVAL_CSV, "eval/avg_episode_length", "eval episode length (unassisted, steps)"),
          (EVAL_CSV, "eval/episode_progress", "eval distance walked (unassisted, m)"),
          (EVAL_CSV, "eval/switched", "eval: switched to the target (share)"),
          (TRAINING_CSV, "episode/success", "training success (assisted; setup: sampled)"),
          (TRAINING_CSV, "episode/setup_reward", "setup reward per setup step"),
          (TRAINING_CSV, "episode/switch_distance", "switch distance before the artifact (m)"),
          (TRAINING_CSV, "episode/assist_per_step", "assistance level"),
          (TRAINING_CSV, "episode/difficulty_per_step", "curriculum: terrain difficulty"),
          (TRAINING_CSV, "episode/push_per_step", "curriculum: push level"))


def plot_curves(run_dir: pathlib.Path, png: pathlib.Path):
  """Learning curves of a run directory's CSVs (the panels whose data exist)."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  tables = {}
  for name in {c[0] for c in CURVES}:
    path = pathlib.Path(run_dir) / name
    if path.exists():
      with path.open() as f:
        tables[name] = list(csv.DictReader(f))
  panels = [c for c in CURVES if tables.get(c[0]) and c[1] in tables[c[0]][0]]
  if not panels:
    return
  cols = min(3, len(panels))
  rows = math.ceil(len(panels) / cols)
  fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), dpi=110, squeeze=False)
  for ax in axes.flat[len(panels):]:
    ax.axis("off")
  for ax, (name, key, title) in zip(axes.flat, panels):
    rows = tables[name]
    ax.plot([float(r["step"]) for r in rows], [float(r.get(key) or math.nan) for r in rows])
    ax.set_xlabel("env steps")
    ax.set_title(title)
    ax.grid(alpha=0.3)
  fig.tight_layout()
  fig.savefig(png)
  plt.close(fig)
