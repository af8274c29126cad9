"""docs/examples/tour.ipynb runs end to end (nbclient): the §V.1 run, a basin study and a law
comparison through the Python API, with the notebook's own checks of the paper's claims."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TOUR = ROOT / "docs" / "examples" / "tour.ipynb"


@pytest.mark.slow
@pytest.mark.dask
@pytest.mark.subprocess
def test_the_tour_notebook_runs(tmp_path, monkeypatch, dask_scheduler):
    import nbformat
    from nbclient import NotebookClient

    # the kernel inherits the environment: the session's cluster for its sweeps, and a temporary
    # directory of the test's, so the notebook's sweep directories go with it
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", dask_scheduler)
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    nb = nbformat.read(TOUR, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(TOUR.parent)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    def images(cell) -> int:
        return sum("image/png" in o.get("data", {}) for o in cell.outputs)

    code = [c for c in nb.cells if c.cell_type == "code"]
    drawn = next(c for c in code if "plt.subplots" in c.source)
    assert images(drawn) == 1  # inline: importing lcons.plot must not take the notebook's backend away
    assert sum(images(c) for c in code) == 5  # and the basin's two figures, the comparison's two
    assert [p.name for p in tmp_path.iterdir()][0].startswith("lcons-tour-")


def test_the_tour_is_kept_without_outputs():
    """Its outputs are the run's to make (figures would bloat the repository and go stale)."""
    import nbformat

    nb = nbformat.read(TOUR, as_version=4)
    nbformat.validate(nb)
    assert all(not c.get("outputs") and c.get("execution_count") is None for c in nb.cells if c.cell_type == "code")
