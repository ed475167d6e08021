"""The notebooks execute top to bottom (nbclient, a fresh kernel each, on a small run made inside).

The fast notebooks start together in worker threads (one kernel each: kernel start-up and imports dominate
and overlap); each test then waits for its own. In the default run ``analysis`` is pointed
(``SWARM_FOLLOW_RUN_DIR``) at a copy of the short run the report tests fly (tests/report_run.py) instead
of flying its own; the ``slow`` tests execute it with its own run, and ``thesis_reproduction`` (five runs,
about a minute here). Temporary run folders of the notebooks go to the test's temp dir.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from tests.report.report_run import short_run_dir

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
FAST = ("analysis.ipynb", "pid_design.ipynb")
TIMEOUT_S = 300


def execute(name: str, workdir: Path) -> Any:
    """Execute ``notebooks/<name>`` in a fresh kernel (it inherits this process' environment); returns the
    executed notebook (raises on the first failing cell)."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=TIMEOUT_S, kernel_name="python3", resources={"metadata": {"path": str(workdir)}}
    )
    client.execute()
    return nb


def _outputs(nb: Any) -> tuple[str, int]:
    """All stdout/plain-text output of the notebook, and the number of images it displayed."""
    text, images = [], 0
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream":
                text.append(out["text"])
            data = out.get("data", {})
            if "image/png" in data:
                images += 1
            if "text/plain" in data:
                text.append(data["text/plain"])
    return "\n".join(text), images


@pytest.fixture(scope="module")
def fast_runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Future[Any]]]:
    tmp = tmp_path_factory.mktemp("notebooks")
    run_copy = tmp / "run"
    shutil.copytree(short_run_dir(), run_copy)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TMPDIR", str(tmp))  # the kernels' tempfile.mkdtemp() run folders land here
        mp.setenv("SWARM_FOLLOW_RUN_DIR", str(run_copy))
        with ThreadPoolExecutor(len(FAST)) as pool:
            futures = {name: pool.submit(execute, name, tmp) for name in FAST}
            yield futures


def _check_analysis(nb: Any) -> None:
    text, images = _outputs(nb)
    assert images >= 8  # three figures by hand, the report's five
    assert "RMS slot error" in text and "(summary.json:" in text
    assert "report.html" in text and "tracks.kml" in text


@pytest.mark.slow
def test_analysis_notebook_on_a_given_run(fast_runs: dict[str, Future[Any]]) -> None:
    nb = fast_runs["analysis.ipynb"].result()
    _check_analysis(nb)
    assert "flew" not in _outputs(nb)[0]  # it analysed the given run, it did not fly one


@pytest.mark.slow
def test_analysis_notebook_on_its_own_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.delenv("SWARM_FOLLOW_RUN_DIR", raising=False)
    nb = execute("analysis.ipynb", tmp_path)
    _check_analysis(nb)
    assert "flew" in _outputs(nb)[0] and str(tmp_path) in _outputs(nb)[0]


@pytest.mark.slow
def test_pid_design_notebook(fast_runs: dict[str, Future[Any]]) -> None:
    nb = fast_runs["pid_design.ipynb"].result()
    text, images = _outputs(nb)
    assert images == 3  # Bode, step/ramp, the simulator's step with the fitted model
    assert "fitted: VelocityModel(" in text and "phase_margin_deg" in text


@pytest.mark.slow
def test_thesis_reproduction_notebook(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    nb = execute("thesis_reproduction.ipynb", tmp_path)
    text, images = _outputs(nb)
    assert images == 2  # figure 4.1 overlay and a plan view
    for law in ("followme", "predict", "velocity", "pid", "ffpid"):
        assert law in text


def test_notebooks_are_committed_without_outputs() -> None:
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert not cell.outputs and cell.execution_count is None, f"{path.name}: clear the outputs"
    assert {p.name for p in NOTEBOOKS.glob("*.ipynb")} >= {*FAST, "thesis_reproduction.ipynb"}
