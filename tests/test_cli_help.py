"""Every command's help as a new user reads it (issue 16, item 6, and item 9's rule).

One style everywhere: ``-h``, flags as ``--force/--no-force`` with no value column, values in
typer's ``<type>`` (choices listed), arguments in capitals, an example in every command's
help; ``eval`` (a suite) and ``evaluate`` (one trajectory) each point at the other.
"""

from __future__ import annotations

import re

import pytest

from support.cli import luojia

COMMANDS = [
    ["demo"],
    ["eval"],
    ["evaluate"],
    ["export"],
    ["grid"],
    ["info"],
    ["map"],
    ["plan"],
    ["report"],
    ["simulate"],
    ["datasets", "make"],
    ["datasets", "list"],
]


def _help(args: list[str]) -> str:
    proc = luojia([*args, "-h"])
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    return proc.stdout


@pytest.mark.parametrize("args", COMMANDS, ids=" ".join)
def test_every_command_has_short_help_flags_and_an_example(args: list[str]) -> None:
    text = _help(args)
    assert text == luojia([*args, "--help"]).stdout
    assert "<bool>" not in text  # flags take no value
    assert "Examples:" in text
    examples = text[text.index("Examples:") :]
    assert re.search(rf"luojia {' '.join(args)} ", examples), examples
    usage = text[text.index("Usage:") :].splitlines()[0]
    assert not re.search(r"\{[a-z_]+\}", usage), usage  # arguments in capitals: {INPUT}


def test_flags_are_on_off_pairs() -> None:
    text = _help(["map"])
    for name in ("imu", "force"):
        assert re.search(rf"--{name}\s+--no-{name}\s", text), name
    assert re.search(r"--json\s+--no-json\s", _help(["info"]))
    assert re.search(r"--plots\s+--no-plots\s", _help(["eval"]))


@pytest.mark.parametrize(
    ("args", "choices"),
    [
        (["map"], "<auto|g|mps2>"),
        (["info"], "<auto|g|mps2>"),
        (["evaluate"], "<none|se3|sim3>"),
        (["evaluate"], "<auto|tum|kitti|csv>"),
        (["evaluate"], "<reference|estimate>"),
        (["export"], "<ply|pcd|las|laz|bt|ot|pgm|png>"),
        (["simulate"], "<gentle|aggressive>"),
        (["simulate"], "<lab|corridor|cave|mine>"),
        (["eval"], "<local|dask>"),
        (["datasets", "make"], "<bag|mcap>"),
    ],
)
def test_choices_are_listed(args: list[str], choices: str) -> None:
    assert choices in _help(args)


def test_the_cli_choices_are_the_librarys() -> None:
    """The choices are spelled out in the CLI (importing the simulator loads open3d)."""
    from luojia_cli.commands.evaluate import Align
    from luojia_cli.commands.export import Format
    from luojia_cli.commands.simulate import Profile, Scene
    from luojia_cli.common import ImuUnits
    from luojia_map.evaluation.metrics import ALIGNMENTS
    from luojia_map.export import FORMATS
    from luojia_map.io.imu_units import IMU_UNITS
    from luojia_map.sim import PROFILES, SCENES

    assert tuple(s.value for s in Scene) == tuple(SCENES)
    assert tuple(p.value for p in Profile) == tuple(PROFILES)
    assert tuple(f.value for f in Format) == tuple(FORMATS)
    assert tuple(a.value for a in Align) == ALIGNMENTS
    assert set(u.value for u in ImuUnits) == set(IMU_UNITS)


def test_eval_and_evaluate_cannot_be_confused() -> None:
    eval_help, evaluate_help = _help(["eval"]), _help(["evaluate"])
    assert "SUITE" in eval_help and "luojia evaluate" in eval_help
    assert "ONE trajectory" in evaluate_help and "luojia eval`" in evaluate_help
    listing = _help([])
    assert re.search(r"eval\s+Evaluate a SUITE", listing)
    assert re.search(r"evaluate\s+Score ONE trajectory", listing)


def test_the_output_rule_is_in_the_help() -> None:
    """Item 9: every default output goes in the working folder, and the help says so."""
    assert "working folder" in _help([])
    for args in (["map"], ["plan"], ["eval"], ["demo"], ["datasets", "make"]):
        assert "in the working folder" in " ".join(_help(args).split()), args
    assert "--imu-units" in _help(["map"])
