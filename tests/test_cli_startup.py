"""Start-up of ``import skimsk`` and ``skimsk --help``: no stage, no heavy library imported
(issue 21: a subcommand's module is imported only when it runs)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("skimsk.twin", "skimsk.gap", "skimsk.ik", "skimsk.dynamics.id", "skimsk.model", "scipy.integrate",
         "scipy.signal", "scipy", "pinocchio", "casadi", "matplotlib")


def _modules_after(code: str) -> set[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json\n"
                          "print(json.dumps(sorted(sys.modules)))"],
                         capture_output=True, text=True, env=env, check=True).stdout
    return set(json.loads(out.strip().splitlines()[-1]))


def test_import_skimsk_is_light():
    mods = _modules_after("import skimsk")
    assert not [m for m in HEAVY if m in mods]
    assert "numpy" not in mods            # the types load on first use
    assert "skimsk.types" not in mods
    mods = _modules_after("import skimsk; skimsk.Motion")
    assert "skimsk.types" in mods and "skimsk.twin" not in mods


def test_help_imports_no_command_module():
    code = ("import contextlib, io\nfrom skimsk.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n        main(['--help'])\n    except SystemExit:\n        pass")
    mods = _modules_after(code)
    assert not [m for m in HEAVY if m in mods]
    assert "numpy" not in mods


def test_command_table_resolves():
    """Every listed command's module exists and provides add_arguments and run; a missing
    module is not listed (checked without importing its parents)."""
    import importlib

    from skimsk import cli
    assert not cli._available("skimsk.no_such_stage.cli")
    assert not cli._available("skimsk.twin.no_such_module")
    for name, (module, _) in cli.COMMANDS.items():
        assert cli._available(module), (name, module)
        mod = importlib.import_module(module)
        assert callable(mod.add_arguments) and callable(mod.run), name


@pytest.mark.parametrize("argv", [["--version"], ["nope"]])
def test_version_and_unknown_command(argv, capsys):
    from skimsk.cli import main
    with pytest.raises(SystemExit) as e:
        main(argv)
    out = capsys.readouterr()
    if argv == ["--version"]:
        assert e.value.code == 0 and out.out.startswith("skimsk")
    else:
        assert e.value.code == 2 and "unknown command 'nope'" in out.err


def test_the_trial_path_imports_neither_scipy_interpolate_nor_optimize():
    """What ``skimsk gap TRIAL`` imports to run a trial stays off scipy.interpolate and
    scipy.optimize (~0.4 s of start-up: skimsk.video.bspline, video.surface.ThinPlate and
    video.dlt.refine_reprojection stand in; scipy is imported inside the rare paths)."""
    mods = _modules_after("import skimsk.gap.cli, skimsk.gap.report, skimsk.gap.effects, "
                          "skimsk.pipeline.turn, skimsk.video.process, skimsk.video.surface, "
                          "skimsk.ik.solver, skimsk.dynamics.id, skimsk.dynamics.kinfilter, "
                          "skimsk.gap.noise, skimsk.gap.chain")
    assert "skimsk.gap.attribution" in mods
    assert not [m for m in ("scipy.interpolate", "scipy.optimize", "scipy.signal",
                            "scipy.integrate", "casadi", "matplotlib") if m in mods]
