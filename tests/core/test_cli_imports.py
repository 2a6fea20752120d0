"""A command module or package that fails to import is
an error naming it, never a silently missing command."""

from __future__ import annotations

import argparse
import textwrap

import pytest

from m2hri_edge import cli


def _stage(tmp_path, monkeypatch, name: str, body: str) -> None:
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(body))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(cli, "_STAGE_COMMANDS", (name,))


def test_a_stage_that_imports_a_missing_package_is_an_error_naming_both(tmp_path, monkeypatch, capsys):
    _stage(tmp_path, monkeypatch, "stage_needs_missing", """
        import no_such_package_m2hri

        def register(subparsers):
            subparsers.add_parser("never")
    """)
    assert cli.main(["anything"]) == 2
    err = capsys.readouterr().err
    assert "stage_needs_missing" in err and "'no_such_package_m2hri'" in err
    assert "Traceback" not in err


def test_a_missing_stage_module_is_an_error_not_a_skipped_command(monkeypatch, capsys):
    monkeypatch.setattr(cli, "_STAGE_COMMANDS", ("m2hri_edge.cpu_features", "m2hri_edge.no_such_stage"))
    assert cli.main(["doctor"]) == 2
    assert "m2hri_edge.no_such_stage" in capsys.readouterr().err


def test_a_command_missing_an_optional_extra_names_the_extra(tmp_path, monkeypatch, capsys):
    _stage(tmp_path, monkeypatch, "stage_needs_twin", """
        def _run(args):
            raise ModuleNotFoundError("No module named 'pybullet'", name="pybullet")

        def register(subparsers):
            subparsers.add_parser("sim").set_defaults(func=_run)
    """)
    assert cli.main(["sim"]) == 2
    err = capsys.readouterr().err
    assert "m2hri sim" in err and "'pybullet'" in err and "m2hri-edge[twin]" in err


def test_a_missing_module_of_this_project_at_run_time_is_raised(tmp_path, monkeypatch):
    _stage(tmp_path, monkeypatch, "stage_broken_inside", """
        def _run(args):
            import m2hri_edge.no_such_module  # noqa: F401

        def register(subparsers):
            subparsers.add_parser("broken").set_defaults(func=_run)
    """)
    with pytest.raises(ModuleNotFoundError, match="m2hri_edge.no_such_module"):
        cli.main(["broken"])


def test_every_stage_module_imports_here():
    parser = cli.build_parser()
    commands = next(a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert {"run", "models", "twin", "memory", "study", "console"} <= set(commands)
