"""The package's layout: stages import one way (artifacts -> sim -> policies -> training ->
evaluation), no module-level import cycle, and no code outside mjx_setup/artifacts names an
artifact (adding one is adding its file)."""
import ast
import pathlib

from mjx_setup import artifacts

PACKAGE = pathlib.Path(__file__).parents[1] / "mjx_setup"
STAGES = ("artifacts", "sim", "policies", "training", "evaluation")
UTILITIES = ("paths", "cli")   # shared by every stage; they import no stage


def modules():
  for path in sorted(PACKAGE.rglob("*.py")):
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
    yield name, ast.parse(path.read_text())


def imported(tree, module_level_only=False):
  """The mjx_setup modules a module imports (`from mjx_setup.x import y` counts y if a module)."""
  nodes = tree.body if module_level_only else ast.walk(tree)
  for node in nodes:
    if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("mjx_setup"):
      for alias in node.names:
        candidate = f"{node.module}.{alias.name}"
        yield candidate if (PACKAGE.parent / (candidate.replace(".", "/") + ".py")).exists() \
            or (PACKAGE.parent / candidate.replace(".", "/")).is_dir() else node.module
    elif isinstance(node, ast.Import):
      yield from (a.name for a in node.names if a.name.startswith("mjx_setup"))


def stage(module: str):
  parts = module.split(".")
  if len(parts) < 2 or parts[1] in UTILITIES:
    return -1
  return STAGES.index(parts[1])


def test_every_module_is_in_a_stage_or_a_utility():
  for name, _ in modules():
    parts = name.split(".")
    assert len(parts) == 1 or parts[1] in STAGES + UTILITIES, name


def test_stages_import_one_way():
  upward = [f"{name} imports {other}" for name, tree in modules() for other in imported(tree)
            if stage(other) > stage(name) or (stage(name) == -1 and name != "mjx_setup"
                                              and stage(other) >= 0)]
  assert not upward, upward


def test_no_module_level_import_cycle():
  graph = {name: set(imported(tree, module_level_only=True)) for name, tree in modules()}
  state = {}

  def visit(node, path):
    if state.get(node) == "done":
      return
    assert state.get(node) != "open", " -> ".join(path + [node])
    state[node] = "open"
    for nxt in graph.get(node, ()):
      visit(nxt, path + [node])
    state[node] = "done"

  for name in graph:
    visit(name, [])


def test_no_code_outside_the_artifact_files_names_an_artifact():
  names = set(artifacts.NAMES)
  found = []
  for name, tree in modules():
    if name.startswith("mjx_setup.artifacts"):
      continue
    docstrings = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)}
    found += [f"{name}:{node.lineno} {node.value!r}" for node in ast.walk(tree)
              if isinstance(node, ast.Constant) and node.value in names and id(node) not in docstrings]
  assert not found, found
