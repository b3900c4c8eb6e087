"""The package stands on its own: a wheel built from the checkout, installed
with pip into a fresh virtual environment outside the checkout, runs the
README's library example, finding its models and scenarios through Drake's
package map inside the installed package.  And its modules say in a few lines
what each holds (the discussion is in docs/)."""

import ast
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_example() -> str:
    """The README's library example, as the README shows it."""
    text = (ROOT / "README.md").read_text()
    start = text.index("```python\n", text.index("## Use it as a library")) + len("```python\n")
    return text[start:text.index("```", start)]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
                   check=True, capture_output=True, timeout=300)
    (path,) = out.glob("drake_anc-*.whl")
    return path


def test_the_wheel_carries_models_scenarios_and_studies(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "drake_anc/models/package.xml" in names
    assert "drake_anc/models/puma560/puma560.urdf" in names
    shipped = {p.name for p in (ROOT / "scenarios").glob("*.yaml")}
    assert {n.split("/")[-1] for n in names if n.startswith("drake_anc/scenarios/")} == shipped
    studies = {p.name for p in (ROOT / "studies").glob("*.yaml")}
    assert {n.split("/")[-1] for n in names if n.startswith("drake_anc/studies_data/")} == studies
    assert not any(n.startswith(("tests/", "apps/", "docs/")) for n in names)
    # Every subpackage of the checkout is in it (pyproject.toml lists them one by one).
    packages = {p.relative_to(ROOT).as_posix() for p in (ROOT / "drake_anc").rglob("__init__.py")}
    assert packages <= names, sorted(packages - names)


@pytest.mark.slow
def test_pip_install_into_a_fresh_venv_runs_the_readme_example(wheel, tmp_path):
    """A real ``pip install`` of the wheel into a new venv (its dependencies
    are this environment's, made visible by a path file, so nothing is
    downloaded), then the README example run from a folder outside the
    checkout."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    # This environment's packages (drake, numpy, ...) without its editable drake_anc:
    # a path added by a .pth file does not run the .pth files it holds.
    Path(site, "parent_environment.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    # Without PYTHONPATH: a checkout on it (its drake_anc.egg-info) would make pip see drake_anc as installed.
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)], check=True,
                   capture_output=True, timeout=300, env=env)
    work = tmp_path / "elsewhere"
    work.mkdir()
    example = readme_example() + "\nimport drake_anc.paths as p\nprint('MODELS', p.models_dir())\n"
    env["DRAKE_ANC_CACHE_DIR"] = os.environ.get("DRAKE_ANC_CACHE_DIR", str(Path.home() / ".cache" / "drake_anc"))
    r = subprocess.run([str(python), "-c", example], cwd=work, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    models = next(line for line in r.stdout.splitlines() if line.startswith("MODELS")).split(" ", 1)[1]
    assert Path(models).is_relative_to(Path(site)), models  # the installed copy, not the checkout
    assert "position error" in r.stdout


def test_module_docstrings_are_short():
    """Every module's docstring under drake_anc/ says what the module holds in
    a few lines; the discussion is in docs/ (docs/architecture.md)."""
    long = {}
    for path in sorted((ROOT / "drake_anc").rglob("*.py")):
        doc = ast.get_docstring(ast.parse(path.read_text(), str(path)))
        if doc is not None and len(doc.strip().splitlines()) > 12:
            long[path.relative_to(ROOT).as_posix()] = len(doc.strip().splitlines())
    assert not long, f"module docstrings over 12 lines (move the discussion to docs/): {long}"
