"""The example notebook runs as a user would run it, offline: a kernel, the sample, a sheet.

Executed with nbclient on an ipykernel kernel of this Python; its outputs must hold
the sheet as an image and short text reprs (a summary printed in a notebook was once
a megabyte of PNG bytes as text).
"""

from __future__ import annotations

import base64
import io
import json

import pytest

from conftest import REPO

NOTEBOOK = REPO / "examples" / "quickstart.ipynb"


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    if not NOTEBOOK.is_file():
        pytest.skip("examples/ is not part of this tree")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit the notebook without outputs"
    work = tmp_path_factory.mktemp("notebook")
    nbclient.NotebookClient(nb, kernel_name="python3", timeout=300,
                            resources={"metadata": {"path": str(work)}}).execute()
    return nb


def _outputs(nb):
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]


def test_the_notebook_shows_the_sheet_as_an_image(executed):
    from PIL import Image

    images = [o["data"]["image/png"] for o in _outputs(executed) if "image/png" in o.get("data", {})]
    assert len(images) == 1
    img = Image.open(io.BytesIO(base64.b64decode(images[0]))).convert("RGB")
    assert img.size[0] > 400 and len(img.getcolors(1 << 24)) > 50  # a drawn sheet, not a blank


def test_the_notebook_text_is_small(executed):
    texts = [o["data"]["text/plain"] for o in _outputs(executed) if "text/plain" in o.get("data", {})]
    texts += [o["text"] for o in _outputs(executed) if o.get("output_type") == "stream"]
    assert texts and all(len(t) < 400 for t in texts), [t[:80] for t in texts]
    joined = "\n".join(texts)
    for fragment in ("Clip('sample_02', 300 frames at 120 fps", "Selection(logical, ", "Poses(", "FeatureMatrix(",
                     "Summary('sample_02', "):
        assert fragment in joined, fragment
    assert not any(o.get("output_type") == "error" for o in _outputs(executed))
    # Without the image, the whole executed notebook is a few kilobytes.
    for o in _outputs(executed):
        o.get("data", {}).pop("image/png", None)
    assert len(json.dumps(executed)) < 20_000
