"""Options of single co-design methods (train.codesign.settings.METHOD_OPTIONS): one declaration
each, in its method's group; given to another method they are refused in one line naming the
option and the methods it applies to, from the Python API, the CLI and a config file alike."""

import dataclasses
import json

import pytest
from pendular.train.cli import main as cli
from pendular.train.codesign import CodesignConfig
from pendular.train.codesign.methods import STEPS
from pendular.train.codesign.settings import METHOD_OPTIONS, LocalSearchOptions, PaperOptions, RunOptions

PEND = {"env": "pendulum", "env_kwargs": {"horizon": 20}}
#: a value other than the default (and than the "off" value) of every single-method option
GIVEN = {
    "lr": 0.05,
    "optimizer": "SGD",
    "optimizer_kwargs": {"momentum": 0.5},
    "grad_tol": 1e-3,
    "screen": 4,
    "basin_check": False,
    "sweep_points": 5,
    "sweep_vertices": False,
}


def test_every_option_is_declared_once_in_one_group():
    groups = [RunOptions, *METHOD_OPTIONS]
    names = [f.name for g in groups for f in dataclasses.fields(g)]
    assert len(names) == len(set(names))
    assert set(names) == {f.name for f in dataclasses.fields(CodesignConfig)}
    assert set(GIVEN) == {f.name for g in METHOD_OPTIONS for f in dataclasses.fields(g)}
    # every method a group names exists, and every method's options are some group's
    assert {m for g in METHOD_OPTIONS for m in g.methods} == set(STEPS)


@pytest.mark.parametrize("name", sorted(GIVEN))
def test_an_option_of_another_method_is_refused_naming_it(name):
    group = PaperOptions if name in {f.name for f in dataclasses.fields(PaperOptions)} else LocalSearchOptions
    for method in STEPS:
        config = CodesignConfig(**PEND, method=method, **{name: GIVEN[name]})
        if method in group.methods:
            assert config.resolved().method == method
            continue
        with pytest.raises(ValueError) as info:
            config.resolved()
        message = str(info.value)
        assert "\n" not in message and message.startswith(f"{name} applies to method")
        assert all(f"'{m}'" in message for m in group.methods) and f"with method '{method}'" in message


def test_an_option_at_its_default_or_off_is_accepted_by_every_method():
    for method in STEPS:
        # (global draws its extra starts from the screen: one start without it)
        config = CodesignConfig(**PEND, method=method, starts=1, screen=0, sweep_points=0, grad_tol=1e-6)
        assert config.resolved().method == method


def test_cli_and_config_file_refuse_it_in_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli(["codesign", "--env", "pendulum", "--method", "paper", "--screen", "4", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "screen applies to methods 'newton' and 'global' only" in err
    assert not out.exists()
    saved = tmp_path / "config.json"
    saved.write_text(json.dumps({"config": {"env": "pendulum", "method": "newton", "lr": 0.1}}))
    assert cli(["codesign", "--config", str(saved), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "lr applies to method 'paper' only" in err
    assert not out.exists()


def test_help_lists_each_group_of_options_under_its_methods(capsys):
    try:
        cli(["codesign", "--help"])
    except SystemExit:
        pass
    text = capsys.readouterr().out
    paper, local = text.index("PaperOptions: The options of method paper only"), text.index("LocalSearchOptions:")
    assert paper < text.index("  --grad-tol", paper) < local < text.index("  --sweep-vertices", local)
    assert text.index("  --grad-tol") > paper and text.index("  --sweep-vertices") > local  # listed once, there
