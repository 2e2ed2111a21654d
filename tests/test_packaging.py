"""The package installs like one: a wheel carries the parameter files, and the installed package
finds them from any working directory (no source checkout needed)."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

import rpc

ROOT = Path(__file__).resolve().parents[1]
DATA_FILES = ("vehicles/bus_12m.toml", "actuator_fourposter.toml", "rig.toml", "paper_results.toml", "realistic.toml",
              "studies/example.toml", "schedules/example.toml")


def test_version_is_written_once() -> None:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in meta and "version" in meta["dynamic"]
    assert rpc.__version__.count(".") == 2


def test_every_package_is_listed() -> None:
    """pyproject.toml lists the packages by hand: a new subpackage must be added there."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for top in ("plant", "innerloop", "identification", "rpc")
             for p in (ROOT / top).rglob("__init__.py")}
    assert listed == found | {"plant.data"}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    build = ROOT / "build"
    had_build = build.exists()
    try:
        subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
                       check=True, capture_output=True, text=True)
    finally:            # setuptools builds in the checkout's build/: leave the checkout as it was
        if not had_build and build.exists():
            import shutil

            shutil.rmtree(build, ignore_errors=True)
    (path,) = out.glob("rpc_toolkit-*.whl")
    return path


@pytest.mark.slow
def test_wheel_carries_the_parameter_files(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in DATA_FILES:
        assert f"plant/data/{f}" in names, f
    assert f"rpc_toolkit-{rpc.__version__}.dist-info/METADATA" in names
    for pkg in ("plant", "innerloop", "identification", "rpc", "rpc/io"):
        assert f"{pkg}/__init__.py" in names, pkg


@pytest.mark.slow
def test_installed_package_finds_its_data_from_elsewhere(wheel: Path, tmp_path: Path) -> None:
    """Unpacked as pip would install it, away from the checkout, run from another folder."""
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site),
                    str(wheel)], check=True, capture_output=True, text=True)
    work = tmp_path / "work"
    work.mkdir()
    code = ("import plant.parameters as p, rpc.campaigns.paper as pp\n"
            "d = p.data_dir(); print(d)\n"
            "b = p.default_bus(); print(b.source_file)\n"
            "print(len(pp.paper_values()))\n")
    env = {k: v for k, v in os.environ.items() if k != "RPC_DATA_DIR"}
    env["PYTHONPATH"] = str(site)
    r = subprocess.run([sys.executable, "-c", code], cwd=work, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    data, bus_file, n_values = r.stdout.split("\n")[:3]
    assert Path(data) == site / "plant" / "data"
    assert Path(bus_file).parent == site / "plant" / "data" / "vehicles"
    assert int(n_values) > 0
