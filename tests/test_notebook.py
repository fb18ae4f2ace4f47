"""The analysis notebook runs top to bottom on a tiny stored sweep and reproduces its table."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from pipeline.sweep import run

from .test_sweep import TINY, app_for

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "analysis.ipynb"


@pytest.mark.slow
def test_notebook_executes_on_a_tiny_store(tmp_path, monkeypatch):
    run(app_for(["+sweep=noise", "cluster=sync", *TINY], tmp_path), progress=False)
    monkeypatch.setenv("PIPELINE_RESULTS", str(tmp_path))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOK.parent)}}
    ).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    table_html = "".join(o.get("data", {}).get("text/html", "") for o in outputs)
    assert "mse_noisy" in table_html and "floor" in table_html
    assert any("image/png" in o.get("data", {}) for o in outputs)
