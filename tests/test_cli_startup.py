"""Building the ``puppetcap`` command line imports no heavy module (numba, SciPy, OpenCV).

``puppetcap --help`` and every command pay for building the parser, so the stage ``cli``
modules import their libraries inside the handlers. Which modules a fresh interpreter has
loaded is checked in a subprocess (this test process has imported everything already).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

from puppetcap.cli import build_parser
from puppetcap.commands import CommandParser
from puppetcap.evaluation.settings import PROTOCOLS, VIAS
from puppetcap.retrieval.search import DEFAULT_VARIANT, VARIANTS

#: Modules whose import costs far more than parsing: the numba and DTW kernels, SciPy,
#: OpenCV, matplotlib.
HEAVY = ("numba", "scipy", "cv2", "matplotlib", "puppetcap.retrieval.dtw")

#: Run ``main(argv)`` in a fresh interpreter; print the exit code, the help text and which
#: HEAVY modules were loaded (after importing the stage packages first, when asked, so
#: that only what the ``cli`` modules add is counted).
_PROBE = """
import contextlib, importlib, importlib.util, io, json, sys
from puppetcap.cli import STAGES, main
argv, heavy, packages_first = json.loads(sys.argv[1])
if packages_first:
    for stage in STAGES:
        importlib.import_module(f"puppetcap.{stage}")
before = [m for m in heavy if m in sys.modules]
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
after = [m for m in heavy if m in sys.modules]
print(json.dumps({"code": code, "help": out.getvalue(), "before": before, "after": after}))
"""

#: Commands whose ``--help`` must stay cheap. ``search`` and ``eval retrieval`` list the
#: variants of :mod:`puppetcap.retrieval.variants` in their options, which they import when
#: used (see :func:`test_search_options_are_added_when_the_command_is_used`), not the search
#: itself.
COMMANDS = [
    ["info"],
    ["convert"],
    ["search"],
    ["eval", "retrieval"],
    ["data", "fetch", "cmu"],
    ["rig", "calibrate"],
    ["detect"],
    ["track"],
    ["markers"],
    ["calibrate-camera"],
    ["simulate"],
    ["eval"],
    ["eval", "tracking"],
    ["eval", "occlusion"],
    ["db", "build"],
    ["db", "info"],
    ["retarget"],
    ["render"],
]


def probe(argv: list[str], heavy: tuple[str, ...], *, packages_first: bool = False) -> dict:
    """Exit code, stdout and loaded heavy modules of ``puppetcap ARGV`` in a new process."""
    result = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps([argv, heavy, packages_first])],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.splitlines()[-1])


def test_help_imports_no_heavy_module() -> None:
    shown = probe(["--help"], HEAVY)
    assert shown["code"] == 0
    assert "usage: puppetcap" in shown["help"]
    assert "search" in shown["help"]
    assert shown["after"] == []


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_command_help_adds_no_heavy_module(command: list[str]) -> None:
    shown = probe([*command, "--help"], HEAVY, packages_first=True)
    assert shown["code"] == 0
    assert f"usage: puppetcap {' '.join(command)}" in shown["help"]
    assert shown["after"] == shown["before"]


def test_search_options_are_added_when_the_command_is_used() -> None:
    light = ("puppetcap.retrieval.variants", "puppetcap.retrieval.search")
    retrieval = (*light, "puppetcap.evaluation.retrieval")
    top = probe(["--help"], retrieval)
    assert top["after"] == []
    used = probe(["search", "--help"], (*retrieval, *HEAVY))
    assert used["code"] == 0
    assert used["after"] == [light[0]]
    assert "{" + ",".join(sorted(VARIANTS)) + "}" in " ".join(used["help"].split())
    ev = probe(["eval", "retrieval", "--help"], (*retrieval, *HEAVY))
    assert ev["code"] == 0
    assert ev["after"] == [light[0]]
    flat = " ".join(ev["help"].split())
    assert "--via {" + ",".join(VIAS) + "}" in flat
    assert "--protocol {" + ",".join(PROTOCOLS) + "}" in flat
    assert ",".join(VARIANTS) in "".join(flat.split())
    args = build_parser().parse_args(["search", "q.json", "--db", "DB", "--variant", "paper"])
    assert (args.variant, args.mode, args.top, args.handler.__name__) == (
        "paper",
        "keyframe",
        5,
        "run_search",
    )
    args = build_parser().parse_args(["eval", "retrieval", "--db", "DB"])
    assert (args.variant, args.via, args.handler.__name__) == (
        DEFAULT_VARIANT,
        "direct",
        "run_eval",
    )
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["search", "q.json", "--db", "DB", "--variant", "no-such"])
    assert exc.value.code == 2


def test_search_and_evaluate_use_the_constants_the_options_list() -> None:
    from puppetcap.evaluation import retrieval as evaluate
    from puppetcap.evaluation import settings
    from puppetcap.retrieval import errors, search, variants

    assert search.VARIANTS is variants.VARIANTS
    assert search.MODES is variants.MODES
    assert search.get_variant(DEFAULT_VARIANT) is variants.DEFAULT
    assert search.RetrievalError is variants.RetrievalError is errors.RetrievalError
    assert (evaluate.VIAS, evaluate.PROTOCOLS) == (settings.VIAS, settings.PROTOCOLS)
    with pytest.raises(search.RetrievalError, match="variant must be one of"):
        variants.get_variant("no-such")


def test_command_parser_adds_arguments_once_on_first_use() -> None:
    calls: list[argparse.ArgumentParser] = []

    def fill(parser: argparse.ArgumentParser) -> None:
        calls.append(parser)
        parser.add_argument("--count", type=int, default=3)

    parser = CommandParser(prog="tool")
    commands = parser.add_subparsers(dest="command", required=True)
    sub = commands.add_parser("run", help="run it", arguments=fill)
    assert "run it" in parser.format_help()
    assert calls == []
    assert parser.parse_args(["run", "--count", "5"]).count == 5
    assert parser.parse_args(["run"]).count == 3
    assert calls == [sub]
    fresh = CommandParser(prog="tool run", arguments=fill)
    assert "--count COUNT" in fresh.format_usage()
    assert calls == [sub, fresh]


def test_stage_packages_import_their_names_on_first_use() -> None:
    """A package's public name comes from its module (then cached); others raise."""
    code = (
        "import sys, puppetcap.pose as pose\n"
        "assert 'puppetcap.pose.solver' not in sys.modules\n"
        "from puppetcap.pose import solve_poses\n"
        "from puppetcap.pose.solver import solve_poses as home\n"
        "assert solve_poses is home and vars(pose)['solve_poses'] is home\n"
        "try:\n"
        "    pose.no_such_name\n"
        "except AttributeError as error:\n"
        "    print(error)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "module 'puppetcap.pose' has no attribute 'no_such_name'"


def test_every_listed_stage_has_commands_and_a_missing_one_fails_loudly(monkeypatch) -> None:
    """Each stage in ``STAGES`` contributes a ``cli`` module; a listed stage without one is
    an error naming it, not a silently shorter command list."""
    import importlib.util

    import puppetcap.cli as cli
    from puppetcap.cli import STAGES

    for stage in STAGES:
        assert importlib.util.find_spec(f"puppetcap.{stage}.cli") is not None, stage
    monkeypatch.setattr(cli, "STAGES", (*STAGES, "no_such_stage"))
    with pytest.raises(cli.MissingStageError, match="'no_such_stage' is listed"):
        cli.build_parser()
    monkeypatch.setattr(cli, "STAGES", ("formats", "skeleton"))  # a package without a cli
    with pytest.raises(cli.MissingStageError, match=r"puppetcap\.skeleton\.cli is missing"):
        cli.build_parser()
