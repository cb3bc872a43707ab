"""The documentation builds warning-free (``sphinx -W``) from the repository's files, with every
gallery example executed, and the pages a reader lands on have what they should.

The build runs in a copy of ``docs/``, ``examples/`` and ``benchmarks/README.md`` (with its
``latest/`` files), so the working tree stays clean; the package is the installed one.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("sphinx_gallery")
pytest.importorskip("numpydoc")
pytest.importorskip("myst_parser")
pytest.importorskip("pydata_sphinx_theme")

import twostage  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ("_build", "auto_examples", "gen_modules", "generated", "sg_execution_times.rst")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    work = tmp_path_factory.mktemp("docs")
    shutil.copytree(ROOT / "docs", work / "docs",
                    ignore=lambda d, names: [n for n in names if n in GENERATED])
    shutil.copytree(ROOT / "examples", work / "examples")
    shutil.copytree(ROOT / "benchmarks", work / "benchmarks", ignore=shutil.ignore_patterns("*.py"))
    out = work / "html"
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                           str(work / "docs"), str(out)], capture_output=True, text=True, cwd=work, timeout=1500)
    assert proc.returncode == 0, f"sphinx -W failed:\n{proc.stderr[-6000:]}"
    return out


def _html(site: Path, page: str) -> str:
    path = site / page
    assert path.is_file(), f"{page} was not built"
    return path.read_text(encoding="utf-8")


def _text(html: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", html))


def test_index_links_every_part(site):
    html = _html(site, "index.html")
    for page in ("getting-started.html", "auto_examples/index.html", "concepts.html", "units.html", "api.html",
                 "config/index.html", "reliability.html", "thesis-results.html", "campaigns.html", "bat.html"):
        assert f'href="{page}' in html, page
    assert "Two-stage optimal control" in _text(html)


def test_api_reference_has_every_public_name(site):
    html = _html(site, "api.html")
    for name in twostage.__all__:
        if name != "__version__":
            assert f"twostage.{name}.html" in html, name
    page = _text(_html(site, "gen_modules/twostage.TimeCostlyResult.html"))
    # numpydoc rendered the result's fields
    for field in ("Attributes", "solution", "trajectory", "scan_certified", "certificate"):
        assert field in page, field
    assert "Parameters" in _text(_html(site, "gen_modules/twostage.solve.html"))


def test_config_reference_is_the_schema(site):
    from twostage.config.registry import PROBLEMS

    for name, kind in PROBLEMS.items():
        page = _text(_html(site, f"config/generated/{name}.html"))
        for path, spec in kind.schema.paths():
            assert path in page, (name, path)


def test_gallery_ran_every_example_with_figures(site):
    examples = sorted(p.stem for p in (ROOT / "examples").glob("plot_*.py"))
    assert len(examples) >= 6
    index = _html(site, "auto_examples/index.html")
    for stem in examples:
        assert f"{stem}.html" in index, stem
        html = _html(site, f"auto_examples/{stem}.html")
        images = re.findall(r'<img src="\.\./_images/(sphx_glr_%s_\d+\.png)"' % stem, html)
        assert images, f"{stem}: no figure inline"
        for img in images:
            assert (site / "_images" / img).stat().st_size > 5000, img
    qc2qp = _text(_html(site, "auto_examples/plot_03_qc2qp_certificate.html"))
    assert "Property I+: True" in qc2qp and "strong duality (certified): True" in qc2qp
    # each solver value agrees with the example's brute-force grid minimum (grid step 3.75e-3)
    values = [float(v) for v in re.findall(r"value (-?[\d.]+)[;,]", qc2qp)]
    grid = [float(v) for v in re.findall(r"brute force on a grid: (-?[\d.]+)", qc2qp)]
    assert len(values) == len(grid) == 2, (values, grid)
    for v, g in zip(values, grid):
        assert v <= g + 1e-9 and g - v < 2e-2, (v, g)
    denied = _text(_html(site, "auto_examples/plot_02_denied_area.html"))
    assert "robust_mpc" in denied and "Recheck of the recorded data" in denied
