"""Paper-style results tables: ours beside the paper's numbers, as Markdown, JSON and a bar plot."""
from __future__ import annotations

import json
import pathlib

from mjx_setup import artifacts
from mjx_setup.policies import checkpoints

# Tidd et al., "Learning Setup Policies", single terrain, 100 runs (Success %, Distance %), from
# each artifact's file where the paper gives them (the jump).
PAPER_SINGLE = {a.name: a.paper["single"] for a in artifacts.ARTIFACTS if "single" in (a.paper or {})}
ROW_NAMES = {"no_setup": "No Setup Policy", "setup": "Setup Policy"}
# Start distance bins (m before the artifact's start) for the per-run breakdown. Within ~0.2 m the
# toes are over the block, and the env's reset stands the robot on its edge, 0.5 m up; within
# 0.35 m the jump target fails from standing; it succeeds standing 0.35-0.9 m out; from 0.9 m the
# setup policy must walk in, and from the oracle's 1.5 m detection distance the walk does that first.
START_BINS = (0.0, 0.2, 0.35, 0.9, 1.5, 2.2)


def by_start(runs: dict, edges: tuple = START_BINS) -> dict:
  """{row: [{from, to, runs, succeeded}]}: the per-run records' successes by their start distance
  (`start`, m from the base to the artifact), in bins [from, to) (the last includes its end, and
  reaches the farthest start: measured from the feet, env `start_x_from`, the bases start farther)."""
  out = {}
  for row, records in runs.items():
    row_edges = (*edges[:-1], max([edges[-1]] + [r["start"] for r in records]))
    bins = []
    for lo, hi in zip(row_edges[:-1], row_edges[1:]):
      inside = [r for r in records
                if lo <= r["start"] < hi or (hi == row_edges[-1] and r["start"] == hi)]
      bins.append({"from": lo, "to": hi, "runs": len(inside),
                   "succeeded": sum(bool(r["success"]) for r in inside)})
    out[row] = bins
  return out


def by_start_markdown(binned: dict) -> str:
  """`by_start` as a Markdown table: successes / runs per start-distance bin and row."""
  edges = next(iter(binned.values()))
  lines = ["| successes / runs by start (base, m before the block) | "
           + " | ".join(f"{b['from']:g}-{b['to']:g}" for b in edges) + " |",
           "|---|" + "---|" * len(edges)]
  for row, bins in binned.items():
    lines.append(f"| {ROW_NAMES.get(row, row)} | "
                 + " | ".join(f"{b['succeeded']} / {b['runs']}" for b in bins) + " |")
  return "\n".join(lines) + "\n"


def single_markdown(terrain: str, results: dict) -> str:
  """A Markdown table of `results` ({row: summary with success, distance, switched,
  mean_switch_x, failed_after_handback}) next to the paper's numbers."""
  paper = PAPER_SINGLE.get(terrain, {})
  lines = [f"| {terrain} ({next(iter(results.values()))['episodes']} runs) | Success % | Distance % "
           "| paper Success % | paper Distance % | switched % | mean switch x from the block (m) "
           "| failed after the hand-back to walk % |",
           "|---|---|---|---|---|---|---|---|"]
  for row, r in results.items():
    ps, pd = paper.get(row, ("-", "-"))
    switch = "-" if r.get("mean_switch_x") is None else f"{r['mean_switch_x']:.2f}"
    lines.append(f"| {ROW_NAMES.get(row, row)} | {r['success']:.1f} | {r['distance']:.1f} | {ps} | {pd} "
                 f"| {r.get('switched', '-')} | {switch} | {r.get('failed_after_handback', '-')} |")
  return "\n".join(lines) + "\n"


def single_plot(terrain: str, results: dict, png: pathlib.Path) -> None:
  """Grouped bars: Success % and Distance % per row, ours and the paper's."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  paper = PAPER_SINGLE.get(terrain, {})
  rows = list(results)
  fig, axes = plt.subplots(1, 2, figsize=(8, 3.2), dpi=110)
  for ax, (i, metric) in zip(axes, enumerate(("success", "distance"))):
    x = range(len(rows))
    ax.bar([k - 0.2 for k in x], [results[r][metric] for r in rows], 0.4, label="mjx_setup")
    ax.bar([k + 0.2 for k in x], [paper.get(r, (float("nan"),) * 2)[i] for r in rows], 0.4,
           label="paper")
    ax.set_xticks(list(x), [ROW_NAMES.get(r, r) for r in rows])
    ax.set_ylim(0, 100)
    ax.set_title(f"{terrain}: {metric.capitalize()} %")
    ax.grid(alpha=0.3, axis="y")
  axes[0].legend()
  fig.tight_layout()
  fig.savefig(png)
  plt.close(fig)


def write_single(out_dir, terrain: str, results: dict, runs: dict = None, settings: dict = None) -> dict:
  """Writes single_<terrain>.md, .json (with the per-run records `runs` and their successes by start
  distance, if given, and what the runs were run with, `settings`) and .png under `out_dir`;
  returns their paths."""
  out_dir = pathlib.Path(out_dir)
  out_dir.mkdir(parents=True, exist_ok=True)
  paths = {ext: out_dir / f"single_{terrain}.{ext}" for ext in ("md", "json", "png")}
  binned = by_start(runs) if runs else None
  paths["md"].write_text(single_markdown(terrain, results)
                         + (f"\n{by_start_markdown(binned)}" if binned else "")
                         + (f"\nRun with: {json.dumps(settings)}\n" if settings else ""))
  paths["json"].write_text(json.dumps({"terrain": terrain, "results": results,
                                       "paper": PAPER_SINGLE.get(terrain), "by_start": binned,
                                       "runs": runs, "settings": settings}, indent=2))
  single_plot(terrain, results, paths["png"])
  return paths


def report(label: str, result: dict, checkpoint, record_key: str, record: bool, as_json: bool) -> None:
  """Prints an evaluation summary (`result` from Episodes.summary plus horizon); optionally stores
  `result` in the checkpoint's manifest under `record_key`; with `as_json` ends with it as JSON."""
  reference = f" (reference {result['reference_speed']:.2f})" if "reference_speed" in result else ""
  print(f"{label}: Success {result['success']:.1f}%  Distance {result['distance']:.1f}%  mean speed "
        f"{result['mean_speed']:.2f} m/s{reference}  ({result['episodes']} episodes, "
        f"{result['horizon']} steps)")
  if record:
    checkpoints.record(checkpoint, record_key, result)
  if as_json:
    print(json.dumps(result))
