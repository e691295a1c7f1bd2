"""Every option of every sub-command says its default (or that it is required) in --help,
`vfkit --version` answers, and the shared integer options say what is allowed."""

from __future__ import annotations

import argparse

import pytest

from vfkit.cli import build_parser, main


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_option_says_its_default_or_that_it_is_required():
    missing = []
    for name, p in _subcommands().items():
        for a in p._actions:
            if isinstance(a, argparse._HelpAction) or not a.option_strings:
                continue
            h = (a.help or "").lower()
            # an option of a required either-or group (stress: --out or --replay) says so
            either = any(a in g._group_actions and g.required for g in p._mutually_exclusive_groups)
            if "default" not in h and not ((a.required or either) and "required" in h):
                missing.append(f"vfkit {name} {a.option_strings[-1]}: {a.help!r}")
    assert not missing, "\n".join(missing)


def test_every_subcommand_has_help_text():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {ca.dest: ca.help for ca in sub._choices_actions}
    assert set(helps) == set(_subcommands())
    assert all(helps.values())


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("vfkit ")


def test_integer_options_name_the_value_and_what_is_allowed(capsys):
    for argv, says in (
        (["stress", "--jobs", "0"], "argument --jobs: 0 is below 1 (allowed: an integer >= 1)"),
        (["study", "--out", "x", "--seed", "-2"], "argument --seed: -2 is below 0 (allowed: an integer >= 0)"),
        (["sweep", "--out", "x", "--jobs", "two"], "argument --jobs: 'two' is not an integer"),
    ):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
        assert says in capsys.readouterr().err, argv
