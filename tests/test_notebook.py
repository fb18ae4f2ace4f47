"""The analysis notebook runs top to bottom on a tiny store of every kind and shows that kind's
tables and figures, each figure once."""

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from pipeline.plots import figures
from pipeline.results import open_results
from pipeline.tables import build_tables

from .tiny_stores import KINDS, tiny_store

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "analysis.ipynb"

#: a column or name that only the right tables of each kind have
EXPECTED = {
    "noise": ("mse_noisy", "noise_crb"),
    "ranges": ("reduced_lower", "ranges_tables_1_3"),
    "identify": ("fit%_high", "identify_fits"),
    "experimental": ("cross_over_own", "two_step"),
    "diagnose": ("held-out gap", "diagnose_fits"),
}


def _execute(folder: Path) -> nbformat.NotebookNode:
    """The notebook run top to bottom on the store in ``folder``, which it finds, as a user points
    it at a store, through ``PIPELINE_RESULTS`` (set in its kernel by a first cell: the kernels run
    side by side, so the variable cannot be set in this process)."""
    nb = nbformat.read(NOTEBOOK, as_version=4)
    setup = f"import os\nos.environ['PIPELINE_RESULTS'] = {str(folder)!r}"
    nb.cells.insert(0, nbformat.v4.new_code_cell(setup))
    NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOK.parent)}}
    ).execute()
    return nb


@pytest.fixture(scope="module")
def executed(tmp_path_factory) -> dict[str, tuple[Path, nbformat.NotebookNode]]:
    """The notebook run on a tiny store of every kind, two kernels at a time (a kernel waits on
    its imports and figures most of the time; the suite runs one test at a time)."""
    folders = {kind: tiny_store(kind, tmp_path_factory) for kind in KINDS}
    with ThreadPoolExecutor(2) as pool:
        notebooks = dict(zip(folders, pool.map(_execute, folders.values()), strict=True))
    return {kind: (folders[kind], notebooks[kind]) for kind in KINDS}


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_notebook_shows_the_tables_and_figures_of_each_kind_of_store(kind, executed):
    folder, nb = executed[kind]
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    errors = [o for o in outputs if o.get("output_type") == "error"]
    assert not errors, errors[0].get("evalue")
    html = "".join(o.get("data", {}).get("text/html", "") for o in outputs)
    text = html + "".join(o.get("data", {}).get("text/markdown", "") for o in outputs)
    column, table = EXPECTED[kind]
    assert column in text and table in text
    if kind != "noise":  # a ranges or fits store must not be shown as a one-row Table 4
        assert "mse_noisy" not in html
    ds = open_results(folder)
    for name in build_tables(ds):
        assert f"### {name}" in text
    # every figure of the store, each exactly once
    names = [name for name, _ in figures(ds)]
    assert names
    pngs = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(pngs) == len(names)
    for name in names:
        assert text.count(f"**{name}**") == 1
