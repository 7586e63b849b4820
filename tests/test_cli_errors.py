"""``python -m fisher_rl``: a bad input (value, file, config key) ends as one line on stderr and
exit code 2, no traceback, unless FISHER_RL_DEBUG=1 asks for it."""

from __future__ import annotations

import ast
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import fisher_rl
from fisher_rl.__main__ import USER_ERRORS, _one_line
from fisher_rl.config import CONF_DIR, check_root_keys, register_configs
from fisher_rl.data import DatasetError
from fisher_rl.stages import STAGES

register_configs()

SRC = Path(fisher_rl.__file__).parent


def _cli(tmp_path, *overrides, **extra_env):
    env = {k: v for k, v in os.environ.items() if k not in ("FISHER_RL_DEBUG", "HYDRA_FULL_ERROR")}
    return subprocess.run(
        [sys.executable, "-m", "fisher_rl", *overrides, f"hydra.run.dir={tmp_path / 'run'}"],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=tmp_path,
        env={**env, **extra_env},
    )


def _cli_in_process(tmp_path, run_cli, *overrides, **env):
    """The CLI in this process with its run dir in ``tmp_path`` and Hydra's logging
    off: (code, stderr lines)."""
    code, _, err = run_cli(
        *overrides,
        f"hydra.run.dir={tmp_path / 'run'}",
        "hydra/job_logging=disabled",
        "hydra/hydra_logging=disabled",
        **env,
    )
    return code, err


def _compose(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose(config_name="config", overrides=list(overrides))


def _one_error_line(out) -> str:
    assert out.returncode == 2, out.stderr[-2000:]
    assert "Traceback" not in out.stdout + out.stderr
    return out.stderr.strip().splitlines()[-1]


def test_inspect_of_a_file_that_is_not_mcap(tmp_path, run_cli):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a dataset\n")
    code, err = _cli_in_process(tmp_path, run_cli, "stage=inspect", f"path={bad}")
    assert (code, err) == (2, [f"error: {bad}: not an MCAP file (bad magic bytes)"])


def test_evaluate_of_a_missing_policy_file(tmp_path, run_cli):
    missing = tmp_path / "nope.pt"
    code, err = _cli_in_process(
        tmp_path, run_cli, "stage=evaluate", f"evaluate.policy={missing}", "evaluate.plot=false"
    )
    assert (code, err) == (2, [f"error: {missing}: no such checkpoint"])


def test_unknown_scenario(tmp_path):
    """Through ``python -m fisher_rl`` itself: exit code 2, one line, no traceback."""
    out = _cli(tmp_path, "stage=rollout", "scenario=atlantis", "rollout.plot=false")
    assert _one_error_line(out) == (
        "error: unknown scenario 'atlantis'; available: 1, 2, 2ccw, 3, 4, 4r8 "
        "(or a path to a scenario YAML file)"
    )


@pytest.mark.skipif(torch.backends.cuda.is_built(), reason="this torch build has CUDA")
def test_a_device_this_torch_build_lacks(tmp_path, run_cli):
    code, err = _cli_in_process(
        tmp_path, run_cli, "stage=rollout", "device=cuda:7", "rollout.plot=false"
    )
    assert (code, err) == (
        2,
        ["error: device 'cuda:7' is not available: this torch build has no CUDA"],
    )


def test_debug_variable_shows_the_traceback(tmp_path, run_cli):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a dataset\n")
    code, _ = _cli_in_process(
        tmp_path, run_cli, "stage=inspect", f"path={bad}", FISHER_RL_DEBUG="1"
    )
    assert (
        isinstance(code, DatasetError) and str(code) == f"{bad}: not an MCAP file (bad magic bytes)"
    )


def _error_classes():
    """Every ``class ...Error`` defined in the package, found in its source."""
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ClassDef) and node.name.endswith("Error"):
                module = ".".join(("fisher_rl", *path.relative_to(SRC).with_suffix("").parts))
                yield getattr(importlib.import_module(module), node.name)


def test_every_error_kind_of_the_project_is_a_one_line_error():
    found = {cls.__name__ for cls in _error_classes()}
    assert {
        "DatasetError",
        "DatasetNotFoundError",
        "SuiteAccessError",
        "NonFiniteLossError",
    } <= found
    for cls in _error_classes():
        assert issubclass(cls, USER_ERRORS), cls


def test_config_key_errors_are_one_line():
    cfg = OmegaConf.create({"stage": "inspect", "inspect": {"recover": False}})
    OmegaConf.set_struct(cfg, True)
    with pytest.raises(KeyError) as err:
        cfg["inspect"]["recvoer"]
    assert isinstance(err.value, USER_ERRORS)
    assert (
        _one_line(err.value)
        == "Key 'recvoer' is not in struct; full_key: inspect.recvoer; object_type=dict"
    )


def test_an_unknown_root_key_in_a_yaml_config_is_refused_naming_it(tmp_path, run_cli):
    """The root is open while Hydra composes it (a stage's choice mounts the settings of the stages
    it runs), so a mistyped root key in a config file would pass composition: check_root_keys
    refuses it, in Python and through the CLI (one line, exit code 2)."""
    (tmp_path / "typo.yaml").write_text(
        "defaults:\n  - config\n  - _self_\n\nmadca:\n  algo:\n    episodes: 3\n"
    )
    with initialize_config_dir(config_dir=str(tmp_path), version_base=None):
        cfg = compose(config_name="typo", overrides=[f"hydra.searchpath=[file://{CONF_DIR}]"])
    assert cfg.madca.algo.episodes == 3 and cfg.stage == "pipeline"  # composed: the root was open
    with pytest.raises(
        ValueError,
        match=r"^unknown config key\(s\) \['madca'\]: neither a root setting nor a "
        r"stage \(.*\bmadac\b.*\)$",
    ):
        check_root_keys(cfg, STAGES)
    check_root_keys(_compose(), STAGES)  # the shipped config: every root key known
    code, err = _cli_in_process(
        tmp_path, run_cli, "-cd", str(tmp_path), "-cn", "typo", "stage=rollout"
    )
    assert code == 2 and len(err) == 1
    line = err[0]
    assert line.startswith(
        "error: unknown config key(s) ['madca']: neither a root setting nor a stage ("
    )
    assert not (tmp_path / "run" / "indicators.json").exists()  # refused before the stage ran


@pytest.mark.parametrize(
    "overrides, line",
    [
        (
            ["stage=madac", "madac.algo.lr_actor=0.1"],
            "error: Could not override 'madac.algo.lr_actor'; To append to your config use "
            "+madac.algo.lr_actor=0.1; Key 'lr_actor' not in 'MADACConfig'; full_key: "
            "madac.algo.lr_actor; reference_type=MADACConfig; object_type=MADACConfig",
        ),
        (
            ["stage=madac", "n_agents=two"],
            "error: Error merging override n_agents=two; Value 'two' of type 'str' could not be "
            "converted to Integer; full_key: n_agents; object_type=Config",
        ),
        (
            ["stage=madac", "madac.algo=["],
            "error: override 'madac.algo=[': no viable alternative at input '['; "
            "See https://hydra.cc/docs/1.2/advanced/override_grammar/basic for details",
        ),
    ],
)
def test_hydra_composition_errors_are_one_line(tmp_path, overrides, line, run_cli):
    """Hydra refuses these before any stage runs, and would print them over several lines."""
    code, err = _cli_in_process(tmp_path, run_cli, *overrides)
    assert (code, err) == (2, [line])
    assert not (tmp_path / "run").exists()


def test_a_missing_config_group_option_lists_the_options_on_one_line(tmp_path, run_cli):
    code, err = _cli_in_process(tmp_path, run_cli, "stage=nosuch")
    prefix = "error: In 'config': Could not find 'stage/nosuch'; Available options in 'stage': "
    assert code == 2 and len(err) == 1 and err[0].startswith(prefix)
    options = err[0][len(prefix) :].split(", ")  # a test may have registered a stage of its own
    assert options == sorted(options)
    assert {
        "cql",
        "dataset",
        "evaluate",
        "expert",
        "gail",
        "inspect",
        "madac",
        "maigdt",
        "masac",
        "pipeline",
        "report",
        "rollout",
        "waypoint",
    } <= set(options)


def test_the_cli_sets_its_variables_for_the_run_and_undoes_them_after(
    tmp_path, monkeypatch, run_cli
):
    import os

    seen = {}

    def record(cfg):
        seen.update({var: os.environ.get(var) for var in ("HYDRA_FULL_ERROR", "FISHER_RL_DEBUG")})
        seen["argv"] = list(sys.argv)

    monkeypatch.setitem(STAGES, "inspect", record)
    code, _ = _cli_in_process(tmp_path, run_cli, "stage=inspect", HYDRA_FULL_ERROR="1")
    assert code == 0
    # what the jobs it starts inherit
    assert seen["HYDRA_FULL_ERROR"] == "1" and seen["FISHER_RL_DEBUG"] == "1"
    # the caller's again
    assert os.environ["HYDRA_FULL_ERROR"] == "1" and "FISHER_RL_DEBUG" not in os.environ
    assert sys.argv[:2] == ["fisher_rl", "stage=inspect"]
    monkeypatch.delenv("HYDRA_FULL_ERROR")
    # a bad input, no traceback asked
    code, err = _cli_in_process(tmp_path, run_cli, "stage=madac", "n_agents=two")
    assert (
        code == 2
        and len(err) == 1
        and "FISHER_RL_DEBUG" not in os.environ
        and "HYDRA_FULL_ERROR" not in os.environ
    )


def test_hydra_full_error_still_shows_the_exception(tmp_path, run_cli):
    from hydra.errors import ConfigCompositionException

    code, _ = _cli_in_process(
        tmp_path, run_cli, "stage=madac", "n_agents=two", HYDRA_FULL_ERROR="1"
    )
    # raised for its traceback, not printed as one line
    assert isinstance(code, ConfigCompositionException)
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a dataset\n")
    code, _ = _cli_in_process(
        tmp_path, run_cli, "stage=inspect", f"path={bad}", HYDRA_FULL_ERROR="1"
    )
    assert isinstance(code, DatasetError)  # a stage's bad input too
