"""The analysis notebooks execute top to bottom (nbclient, the project's Python as the
kernel) on their own small inputs: analysis/trajectory.ipynb runs a 600-step dynamics of a
tiny scene and reads it with MDAnalysis; analysis/path.ipynb computes the path of a tiny
scene and reads it with h5py.  Each must finish without an error and draw its figures."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name, figures", [("trajectory.ipynb", 3), ("path.ipynb", 3)])
def test_notebook_executes(tmp_path, monkeypatch, name, figures):
    for var in ("PYWORKFLOW_DYNAMICS_DIR", "PYWORKFLOW_PATHFILE"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("TMPDIR", str(tmp_path))     # the notebooks' scratch folders
    nb_path = tmp_path / name
    shutil.copy(ROOT / "analysis" / name, nb_path)
    nb = nbformat.read(nb_path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    pngs = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.data]
    assert len(pngs) >= figures
    assert os.path.getsize(ROOT / "analysis" / name) < 1_000_000
