"""The example notebook (docs/notebooks/rock_chop.ipynb) runs as a user would run it, in a
Jupyter kernel (nbclient + ipykernel: CI installs them, see .ci/run), and shows its figures."""

from __future__ import annotations

import pytest

from make_notebook import NOTEBOOK, text

nbclient = pytest.importorskip("nbclient", reason="nbclient and ipykernel run the notebook (CI installs them)")
nbformat = pytest.importorskip("nbformat")
pytest.importorskip("ipykernel")


def test_the_notebook_file_is_what_make_notebook_writes():
    assert NOTEBOOK.read_text(encoding="utf-8") == text(), "run: python tests/make_notebook.py"


@pytest.fixture(scope="module")
def executed():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOK.parent)}})
    client.execute()
    return nb


def outputs(nb):
    return [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]


def test_it_runs_without_an_error(executed):
    errors = [o for o in outputs(executed) if o.output_type == "error"]
    assert not errors, "\n".join(f"{e.ename}: {e.evalue}" for e in errors)


def test_its_output_shows_the_figures_inline(executed):
    images = [o for o in outputs(executed) if "image/png" in o.get("data", {})]
    assert len(images) >= 4  # cycles, phase (rock chop and 1-DoF), energy
    import base64
    import io

    from matplotlib.image import imread

    for o in images:
        picture = imread(io.BytesIO(base64.b64decode(o.data["image/png"])), format="png")
        assert picture.shape[0] > 300 and picture.shape[1] > 300 and picture.std() > 0.05


def test_its_output_has_the_summaries_and_the_viewer(executed):
    streams = "".join(o.get("text", "") for o in outputs(executed) if o.output_type == "stream")
    assert "cutting metrics" in streams and streams.count("trends over cycles") == 2
    html = [o.data["text/html"] for o in outputs(executed) if "text/html" in o.get("data", {})]
    assert any("<iframe" in h and "127.0.0.1" in h for h in html)
