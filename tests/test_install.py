"""A non-editable install works: the wheel carries the configs (``pkg://fisher_rl.conf``), the
scenarios, the suites and the expert weights, and ``python -m fisher_rl`` runs from it alone.

The wheel goes into a fresh venv without its dependencies; those are read from this venv's
site-packages through ``PYTHONPATH`` (which, unlike a site dir, does not run this venv's editable
``.pth`` hook, so the checkout's ``src/`` cannot leak in). ``make check-install`` runs this file.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _run(args, cwd, env=None, timeout=600):
    out = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, (
        f"{args}: exit {out.returncode}\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}"
    )
    return out.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("install")
    source = tmp / "source"  # a copy: setuptools writes build/ and egg-info next to what it builds
    shutil.copytree(
        REPO / "src", source / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info")
    )
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp / "wheel"),
            str(source),
        ],
        cwd=tmp,
    )
    (wheel,) = (tmp / "wheel").glob("fisher_rl-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp)
    py = venv / "bin" / "python"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(py),
            "install",
            "--no-deps",
            "-q",
            str(wheel),
        ],
        cwd=tmp,
    )
    env = {**os.environ, "PYTHONPATH": sysconfig.get_paths()["purelib"], "OMP_NUM_THREADS": "1"}
    work = tmp / "work"  # no src/, conf/ or experiments/ next to it
    work.mkdir()
    return wheel, py, env, work


def test_the_wheel_carries_every_config_and_the_expert_weights(installed):
    wheel = installed[0]
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in (REPO / "src" / "fisher_rl" / "conf").rglob("*.yaml"):
        assert f"fisher_rl/conf/{f.relative_to(REPO / 'src' / 'fisher_rl' / 'conf')}" in names, f
    assert "fisher_rl/experts/weights/waypoint.pt" in names
    assert not any(n.startswith(("tests/", "experiments/", "conf/")) for n in names)


def test_python_m_fisher_rl_runs_from_the_installed_package(installed):
    _, py, env, work = installed
    where = _run([str(py), "-c", "import fisher_rl; print(fisher_rl.__file__)"], cwd=work, env=env)
    assert str(py.parents[1]) in where and str(REPO) not in where
    resolved = _run(
        [str(py), "-m", "fisher_rl", "stage=rollout", "scenario=4", "--cfg", "job", "--resolve"],
        cwd=work,
        env=env,
    )
    assert "stage: rollout" in resolved and "scenario: '4'" in resolved
    # the stage's settings at its own root key, from the wheel's YAML
    assert "\nrollout:\n  policy: pursuit\n" in resolved
    # the wheel's scenario file
    assert "scenario_config:\n  name: '4'\n" in resolved and "radius: 7.2" in resolved
    out = _run(
        [
            str(py),
            "-m",
            "fisher_rl",
            "stage=rollout",
            "scenario=1",
            "rollout.plot=false",
            "hydra.run.dir=run",
        ],
        cwd=work,
        env=env,
    )
    assert "min-distance" in out.lower() or "E(" in out, out[-1000:]
    assert (work / "run" / ".hydra" / "config.yaml").is_file()
