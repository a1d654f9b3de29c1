"""Random option values for every command, through the console script (issue 16, "done when").

Each case takes a command line that works and gives one of its options (or arguments) a
value drawn from what users mistype: negative, zero, NaN, ±inf, huge, tiny, wrong types,
and files of the wrong kind (a folder, a text file, a PNG, a recording where a manifest
goes, a missing path). Whatever the value, the run must end in exit code 0, 2 or 3; a
failure must print exactly one ``error:`` line on stderr (no traceback) and leave nothing
behind in its working folder. The one output a failure may leave is a plan's plan.json when
the optimiser, not the query, failed (its error line points at the file).

The default run is short (a fixed seed, a few dozen cases); ``-m slow`` runs many more.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from conftest import SimBags

from support.cli import error_line, luojia, tree

#: The value pools by kind; a case draws from its option's kind, sometimes from any kind.
NUMBERS = [
    "-1", "0", "-0", "nan", "inf", "-inf", "1e308", "-1e308", "1e-308", "5e-324",
    "99999999999999999999", "abc", "1,2", "", "0x10", "1_0", "--", "1e3",
]  # fmt: skip
INTEGERS = ["-1", "0", "1.5", "99999999999999999999", "nan", "abc", "", "2**8", "7"]
TEXTS = ["", " ", "-", "--x", "ü", "a" * 300, "/nope", "lab,,", ",", "luojia,luojia", "x:Y"]
POINTS = ["1,2", "a,b,c", "nan,0,0", "1e308,0,0", "0,0,0,0", "", "first-pose", "last-pose"]
CHOICES = ["", "LAB", "none ", "auto,g", "0", "x" * 50]
PATH_KINDS = ["missing", "dir", "text", "png", "bag", "toml", "cloud", "map", "devnull"]


@dataclass(frozen=True)
class Spec:
    """A command line that works, and the kind of value each of its parameters takes."""

    base: list[str]
    params: dict[str, str]  # option (or "#0", "#1": the n-th argument) -> value kind
    costly: bool = False  # a valid case runs for seconds (drawn less often)


@dataclass
class Inputs:
    """Files of every kind the cases point at (read-only for the runs)."""

    root: Path
    paths: dict[str, Path] = field(default_factory=dict)

    def path(self, kind: str) -> str:
        return str(self.paths[kind])


SPECS: dict[str, Spec] = {
    "info": Spec(
        ["info", "{bag}"],
        {"#0": "path", "--lidar-topic": "text", "--imu-topic": "text", "--imu-units": "choice"},
    ),
    "map": Spec(
        ["map", "{bag}", "--out", "m", "--max-scans", "5", "--config", "{toml}"],
        {
            "#0": "path",
            "--out": "path",
            "--config": "path",
            "--lidar-topic": "text",
            "--imu-units": "choice",
            "--max-scans": "int",
        },
    ),
    "grid": Spec(
        ["grid", "{map}", "--out", "g.bt"],
        {"#0": "path", "--out": "path", "--resolution": "number"},
    ),
    "export": Spec(
        ["export", "{map}", "--to", "x.ply"],
        {
            "#0": "path",
            "--to": "path",
            "--format": "choice",
            "--height": "number",
            "--resolution": "number",
            "--transform": "path",
        },
    ),
    "plan": Spec(
        ["plan", "--map", "{map}", "--start", "first-pose", "--goal", "last-pose", "--out", "p"],
        {
            "--map": "path",
            "--start": "point",
            "--goal": "point",
            "--max-vel": "number",
            "--max-acc": "number",
            "--max-jerk": "number",
            "--resolution": "number",
            "--inflate": "number",
            "--seed": "int",
            "--out": "path",
        },
    ),
    "pairs": Spec(
        ["plan", "--map", "{map}", "--pairs", "2", "--out", "q"],
        {"--pairs": "int", "--seed": "int", "--inflate": "number", "--resolution": "number"},
    ),
    "evaluate": Spec(
        ["evaluate", "{traj}", "{gt}", "--out", "e"],
        {
            "#0": "path",
            "#1": "path",
            "--format": "choice",
            "--gt-format": "choice",
            "--stamps": "path",
            "--delta": "number",
            "--max-diff": "number",
            "--pairs-from": "choice",
            "--t-offset": "number",
            "--align": "choice",
        },
    ),
    "eval": Spec(
        ["eval", "{suite}", "--out", "ev", "--methods", "luojia", "--no-plots"],
        {
            "#0": "path",
            "--methods": "text",
            "--workers": "int",
            "--executor": "choice",
            "--timeout": "number",
            "--sequences": "text",
            "--rpe-delta": "number",
        },
        costly=True,
    ),
    "simulate": Spec(
        ["simulate", "lab", "--out", "s.bag", "--duration", "0.3"],
        {
            "#0": "choice",
            "--out": "path",
            "--profile": "choice",
            "--duration": "number",
            "--laps": "number",
        },
    ),
    "demo": Spec(
        ["demo", "--out", "d", "--duration", "4"],
        {"--duration": "number", "--seed": "int", "--out": "path"},
        costly=True,
    ),
    "report": Spec(["report", "{map}", "--out", "r.html"], {"#0": "path", "--out": "path"}),
    "datasets make": Spec(
        ["datasets", "make", "synthetic", "--out", "ds", "--scenes", "lab", "--profiles"]
        + ["gentle", "--duration", "0.3"],
        {
            "#0": "choice",
            "--duration": "number",
            "--scenes": "text",
            "--profiles": "text",
            "--seeds": "text",
            "--format": "choice",
        },
    ),
    "datasets list": Spec(["datasets", "list", "{root}"], {"#0": "path"}),
}
POOLS = {"number": NUMBERS, "int": INTEGERS, "text": TEXTS, "point": POINTS, "choice": CHOICES}


@pytest.fixture(scope="module")
def inputs(sim_bags: SimBags, lab_map: Path, tmp_path_factory: pytest.TempPathFactory) -> Inputs:
    root = tmp_path_factory.mktemp("fuzz-inputs")
    bag = sim_bags("lab", 3.0)
    short = sim_bags("lab", 1.0)
    (root / "dir").mkdir()
    (root / "notes.txt").write_text("not a recording, a map or a manifest\n")
    (root / "c.toml").write_text("[output]\noverview = false\n")
    (root / "suite.toml").write_text(
        '[suite]\nname = "tiny"\n[[sequence]]\nname = "lab1"\n'
        f'path = "{short}"\nground_truth = "{short.with_name("lab.gt.tum")}"\n'
    )
    paths = {
        "bag": bag,
        "map": lab_map,
        "traj": lab_map / "trajectory.tum",
        "gt": sim_bags("lab", 8.0).with_name("lab.gt.tum"),
        "toml": root / "c.toml",
        "suite": root / "suite.toml",
        "missing": root / "missing.bag",
        "dir": root / "dir",
        "text": root / "notes.txt",
        "png": lab_map / "overview.png",
        "cloud": lab_map / "map.ply",
        "devnull": Path("/dev/null"),
        "root": root,
    }
    return Inputs(root, paths)


def _argv(spec: Spec, inputs: Inputs) -> list[str]:
    return [a.format(**{k: str(v) for k, v in inputs.paths.items()}) for a in spec.base]


def _draw(kind: str, rng: np.random.Generator, inputs: Inputs) -> str:
    """A value for a parameter of ``kind``: mostly of its kind, a quarter of any kind."""
    if rng.random() < 0.25:
        kind = str(rng.choice([*POOLS, "path"]))
    if kind == "path":
        chosen = str(rng.choice(PATH_KINDS))
        return inputs.path(chosen) if rng.random() < 0.8 else str(rng.choice(NUMBERS + TEXTS))
    return str(rng.choice(POOLS[kind]))


def _with(argv: list[str], spec: Spec, param: str, value: str) -> list[str]:
    """``argv`` with ``param`` set to ``value`` (replaced, or appended when not in it)."""
    out = list(argv)
    if param.startswith("#"):
        n = int(param[1:])
        words = 2 if spec.base[0] == "datasets" else 1  # the command's own words
        out[words + n] = value
    elif param in out:
        out[out.index(param) + 1] = value
    else:
        out += [param, value]
    return out


def cases(seed: int, n: int, inputs: Inputs) -> list[tuple[str, list[str]]]:
    """``n`` (command, argv) cases, every command in turn, costly ones one round in four."""
    rng = np.random.default_rng(seed)
    names = list(SPECS)
    out: list[tuple[str, list[str]]] = []
    turn = 0
    while len(out) < n:
        name = names[turn % len(names)]
        spec = SPECS[name]
        rounds = turn // len(names)
        turn += 1
        if spec.costly and rounds % 4:
            continue
        param = str(rng.choice(list(spec.params)))
        value = _draw(spec.params[param], rng, inputs)
        out.append((name, _with(_argv(spec, inputs), spec, param, value)))
    return out


def check_case(argv: list[str], work: Path) -> int:
    """Run one case in the empty folder ``work``; assert the outcome; return the exit code."""
    proc = luojia(argv, cwd=work, timeout=600)
    what = f"luojia {' '.join(argv)}\nexit {proc.returncode}\n{proc.stderr[-3000:]}"
    assert proc.returncode in (0, 2, 3), what
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr, what
    if proc.returncode != 0:
        line = error_line(proc)
        left = tree(work)
        if proc.returncode == 3 and line.endswith("/plan.json)"):
            kept = Path(line.rsplit("(see ", 1)[1].rstrip(")")).parent.as_posix()
            left = {p for p in left if p != kept and not p.startswith(f"{kept}/")}
        assert left == set(), f"{what}\nleft behind: {sorted(left)}"
    return proc.returncode


def _run(seed: int, n: int, inputs: Inputs, tmp_path: Path) -> dict[int, int]:
    codes: dict[int, int] = {}
    for i, (_, argv) in enumerate(cases(seed, n, inputs)):
        work = tmp_path / f"case{i}"
        work.mkdir()
        code = check_case(argv, work)
        codes[code] = codes.get(code, 0) + 1
        shutil.rmtree(work)
    return codes


def test_every_command_takes_fuzzed_options(inputs: Inputs, tmp_path: Path) -> None:
    codes = _run(0, 40, inputs, tmp_path)
    assert sum(codes.values()) == 40
    assert codes.get(2, 0) >= 20, codes  # most drawn values are refused, each in one line


def test_the_cases_cover_every_command(inputs: Inputs) -> None:
    drawn = {name for name, _ in cases(0, 40, inputs)}
    assert drawn == set(SPECS)


@pytest.mark.slow
def test_every_command_takes_many_fuzzed_options(inputs: Inputs, tmp_path: Path) -> None:
    codes = _run(1, 400, inputs, tmp_path)
    assert sum(codes.values()) == 400
