"""Writes docs/notebooks/rock_chop.ipynb (without outputs) from the cells below:
`python tests/make_notebook.py`. tests/test_notebook.py checks the file is what this writes,
and executes it."""

import json
import sys
from pathlib import Path

NOTEBOOK = Path(__file__).resolve().parent.parent / "docs" / "notebooks" / "rock_chop.ipynb"
cells = []
def md(text): cells.append({"cell_type": "markdown", "metadata": {}, "source": text.strip("\n").splitlines(True)})
def code(text): cells.append({"cell_type": "code", "metadata": {}, "execution_count": None, "outputs": [], "source": text.strip("\n").splitlines(True)})

md("""
# vmdsl in a notebook: compile, simulate, look

This notebook runs the paper's rock chop and its one-degree-of-freedom model, prints their
summaries (with the trends over the cycles), shows the paper's figures inline, and opens the
rerun recording in the web viewer inside the notebook. It runs from `docs/notebooks/` of a vmdsl
checkout (`pip install -e '.[test]' jupyterlab`, then `jupyter lab docs/notebooks/rock_chop.ipynb`);
CI executes it (`tests/test_notebook.py`). See `docs/notebook.md`.
""")
code("""
%matplotlib inline
import tempfile
from pathlib import Path

import vmdsl
from vmdsl import plot
from vmdsl.sim.scene import load_scene
from vmdsl.simulate import simulate
from vmdsl.summary import Run, report

MECHANISMS = Path("../../mechanisms")  # this notebook lives in docs/notebooks/
runs = Path(tempfile.mkdtemp(prefix="vmdsl-notebook-"))  # the run folders
""")
md("""
## Compile and simulate the rock chop

`vmdsl.compile` checks the `.vm` file against the robot (an error is a `vmdsl.CompileError`
with located diagnostics); `simulate` runs it on the scene's MuJoCo plant and writes the run
folder, exactly as `vmdsl simulate` does. The scene knows where the food is: its first slice
goes to the parameter `x0`.
""")
code("""
scene = load_scene("rock_chop")
mech = vmdsl.compile(MECHANISMS / "rock_chop.vm", overrides=[f"x0={scene.slice_x0!r} m"])
result = simulate(mech, scene, 12.0, out_dir=runs / "rock_chop")
rock = Run.from_result(result, mech)
print(report(rock))
""")
md("""
## The paper's figures, inline

Each `vmdsl.plot` function returns a matplotlib `Figure`; the last expression of a cell shows it.
`plot.data(run, kind)` gives the plotted numbers (`.columns`, `.write_csv(path)`).
""")
code("""
plot.cycles_figure(rock)
""")
code("""
plot.phase_figure(rock)
""")
md("""
## The one-degree-of-freedom model

`switching_1dof.vm` has no robot: its virtual mass is the whole system. Its phase portrait shows
the trajectory from rest winding out onto the limit cycle, the switching lines where the rules
fired, and its energy per cycle balances: what the switches inject, the damper dissipates.
""")
code("""
one = vmdsl.compile(MECHANISMS / "switching_1dof.vm")
one_run = Run.from_result(simulate(one, None, 40.0, out_dir=runs / "switching_1dof"), one)
print(report(one_run))
plot.phase_figure(one_run)
""")
code("""
energy = plot.data(one_run, "energy").columns
print("balance residual per cycle [J]:", [round(float(v), 4) for v in energy["balance residual [J]"]])
plot.energy_figure(one_run)
""")
md("""
## The recording, in rerun's web viewer inside the notebook

`vmdsl.record.replay.replay(..., web=True)` serves the recording with the rerun viewer that
rerun-sdk ships (no download) and returns its address; an `IFrame` shows it in the cell. Stop it
with `viewer.stop()`. (With `rerun-notebook` of the same version as rerun-sdk installed,
`rerun.notebook.Viewer` embeds it instead: see `docs/notebook.md`.)
""")
code("""
from IPython.display import IFrame
from vmdsl.record.replay import free_port, replay

url, viewer = replay(runs / "rock_chop" / "recording.rrd", web=True, port=free_port(), quiet=True)
print(url)
IFrame(url, width="100%", height=520)
""")
code("""
code = viewer.stop()  # the web viewer ends with it
""")
nb = {"cells": cells, "metadata": {"kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
      "language_info": {"name": "python"}}, "nbformat": 4, "nbformat_minor": 5}
for i, c in enumerate(cells):
    c["id"] = f"cell-{i}"


def text() -> str:
    """The notebook's file content."""
    return json.dumps(nb, indent=1) + "\n"


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else NOTEBOOK
    out.write_text(text(), encoding="utf-8")
    print(out)
