"""Docs that cannot drift: every key a TOML loader accepts is documented on its page and
every documented key is accepted (the accepted keys are read from the loaders' own tables);
every `vfkit ...` command line in README.md and docs/*.md parses against the real parser
(parse only, nothing runs); every default a --help text states is the option's default.
A failure names the page, the section or line, and the key or option."""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from vfkit.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


# -- markdown ---------------------------------------------------------------------------------


def _fenced(text: str) -> list[tuple[int, str, bool]]:
    """(line number, line, inside a fenced code block) for every line."""
    out, fence = [], False
    for n, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            fence = not fence
            continue
        out.append((n, line, fence))
    return out


def _section(page: Path, heading: str) -> list[str]:
    """The lines under ``heading`` (its level and text, e.g. "## The workspace table") up to
    the next heading of its level or above; refused when the page has no such heading."""
    level = len(heading) - len(heading.lstrip("#"))
    out: list[str] = []
    inside = False
    for _, line, code in _fenced(page.read_text(encoding="utf-8")):
        m = None if code else re.match(r"(#{1,6}) ", line)
        if inside and m and len(m.group(1)) <= level:
            break
        if inside:
            out.append(line)
        if not code and line.strip() == heading:
            inside = True
    assert inside, f"{page.relative_to(ROOT)} has no heading {heading!r} (the keys' section)"
    return out


def _first_column_keys(lines: list[str]) -> set[str]:
    """The keys a section's tables document: the `code` names in each row's first cell, with
    a leading '.' or a table path (``thorax.``, ``R1.``) and brackets taken off."""
    keys: set[str] = set()
    for line in lines:
        if not line.startswith("|") or set(line) <= set("|- :"):
            continue
        cell = line.split("|")[1]
        for name in re.findall(r"`([^`]+)`", cell):
            name = name.strip().strip("[]").split(" ")[0].split("=")[0].strip()
            keys.add(name.rsplit(".", 1)[-1] if "." in name else name)
    return keys


# -- every key a loader accepts is documented, every documented key is accepted ---------------


def _loader_tables() -> list[tuple[str, set[str], Path, str]]:
    """(the loader's table, as its source names it; the keys it accepts; the page; the
    section that documents them). The keys are the loaders' own: add a key to a loader and
    this test asks for its row."""
    from vfkit.controller import servo
    from vfkit.ros2 import config as ros2
    from vfkit.sweep import spec
    from vfkit.workspace import keys as w

    toml, sweep = ROOT / "docs" / "toml.md", ROOT / "docs" / "sweep.md"
    remap = {"remap"}  # [ros2.remap] is documented as a table row
    return [
        ("vfkit.workspace.keys._TOP_KEYS ([workspace])", set(w._TOP_KEYS), toml, "### Top-level keys"),
        ("vfkit.workspace.keys._THORAX_KEYS ([workspace.thorax])", set(w._THORAX_KEYS), toml,
         "### `[workspace.thorax]`"),
        ("vfkit.workspace.keys._INSTRUMENT_KEYS ([workspace.instrument])", set(w._INSTRUMENT_KEYS), toml,
         "### `[workspace.instrument]`"),
        ("vfkit.workspace.keys._ARM_KEYS ([workspace.R1], [workspace.R2])", set(w._ARM_KEYS), toml,
         "### The arms: `[workspace.R1]` and `[workspace.R2]`"),
        ("vfkit.workspace.keys._DH_KEYS ([workspace.R*.dh], .mdh)", set(w._DH_KEYS), toml, "### `dh` and `mdh` tables"),
        ("vfkit.controller.servo.SERVO_KEYS ([workspace.servo], [workspace.R*.servo])", set(servo.SERVO_KEYS),
         toml, "### The servo table: `[workspace.servo]`"),
        ("vfkit.ros2.config._KEYS ([ros2])", set(ros2._KEYS) | remap, toml, "## The `[ros2]` table"),
        ("vfkit.sweep.spec.TOP_KEYS (a sweep spec's top level)", set(spec.TOP_KEYS), sweep, "### Top-level keys"),
        ("vfkit.sweep.spec.OPERATOR_PARAMETERS ([operators])", set(spec.OPERATOR_PARAMETERS), sweep,
         "### The operators"),
    ]


@pytest.mark.parametrize("loader", range(len(_loader_tables())), ids=lambda i: _loader_tables()[i][0])
def test_every_key_a_loader_accepts_is_documented_and_every_documented_key_is_accepted(loader):
    name, accepted, page, heading = _loader_tables()[loader]
    documented = _first_column_keys(_section(page, heading))
    where = f"{page.relative_to(ROOT)}, section {heading!r}"
    missing = sorted(accepted - documented)
    extra = sorted(documented - accepted)
    assert not missing, f"{where}: no row for the key(s) {missing}, which {name} accepts"
    assert not extra, f"{where}: documents the key(s) {extra}, which {name} refuses"


def test_the_sweep_design_and_its_distributions_are_documented_with_their_keys():
    from vfkit.sweep import spec

    page = ROOT / "docs" / "sweep.md"
    design = "\n".join(_section(page, "### The design"))
    missing = [k for k in spec.DESIGN_KEYS if f"`{k}`" not in design and f"`[design.{k}]`" not in design]
    missing += [k for k in spec.DESIGN_KINDS if f'`"{k}"`' not in design]
    assert not missing, f"docs/sweep.md, section '### The design': {missing} (vfkit.sweep.spec.DESIGN_KEYS/KINDS)"
    rows = {}
    for line in _section(page, "### Distributions"):
        m = re.match(r'\| `"(\w+)"`[^|]*\| ([^|]+) \|', line)
        if m:
            rows[m.group(1)] = set(re.findall(r"`(\w+)`", m.group(2)))
    assert set(rows) == set(spec.DISTRIBUTIONS), (
        f"docs/sweep.md, section '### Distributions' lists {sorted(rows)}; vfkit.sweep.spec.DISTRIBUTIONS "
        f"has {sorted(spec.DISTRIBUTIONS)}"
    )
    for kind, (required, optional) in spec.DISTRIBUTIONS.items():
        assert rows[kind] == set(required) | set(optional), (
            f"docs/sweep.md, '### Distributions', {kind!r}: documents {sorted(rows[kind])}, the loader takes "
            f"{sorted(set(required) | set(optional))}"
        )


def test_the_sweep_operator_defaults_are_the_profiles():
    import dataclasses

    from vfkit.sim.operators import OperatorProfile

    defaults = {f.name: f.default for f in dataclasses.fields(OperatorProfile)}
    for line in _section(ROOT / "docs" / "sweep.md", "### The operators"):
        m = re.match(r"\| `(\w+)` \| fixed\(([-0-9.e]+)\), the profile's default \|", line)
        if m:
            assert float(m.group(2)) == defaults[m.group(1)], (
                f"docs/sweep.md, '### The operators': {m.group(1)} fixed({m.group(2)}), the profile's "
                f"default is {defaults[m.group(1)]}"
            )


# -- every command line in the docs parses ----------------------------------------------------


def _printed_blocks_cut(text: str) -> str:
    """``text`` with the bodies of ```text blocks blanked: those show what a command prints
    (``vfkit demo: open http://...``), not command lines."""
    out, printed = [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            printed = (not printed) and line.strip() == "```text"
            out.append(line)
            continue
        out.append("" if printed else line)
    return "\n".join(out)


def _command_lines(*, blocks: bool = True) -> list[tuple[str, str]]:
    """("page:line", the vfkit command line) for every `vfkit ...` in README.md and docs/*.md:
    lines of code blocks (unless ``blocks`` is False; a prompt, `.venv/bin/` or `&&` before it
    allowed, `\\` continuations joined, comments cut; not ```text blocks, which show output)
    and inline `vfkit ...` code spans."""
    out = []
    for page in PAGES:
        rel = page.relative_to(ROOT)
        lines = _fenced(_printed_blocks_cut(page.read_text(encoding="utf-8")))
        k = 0
        while k < len(lines):
            n, line, in_block = lines[k]
            k += 1
            if not in_block:
                out += [(f"{rel}:{n}", span) for span in re.findall(r"`(vfkit [^`]+)`", line)]
                continue
            while line.rstrip().endswith("\\") and k < len(lines):
                line = line.rstrip()[:-1] + " " + lines[k][1]
                k += 1
            for part in re.split(r"&&|;|\|\|", line):
                m = re.match(r"\s*(?:\$ )?(?:\S*/)?vfkit (.*)$", part)
                if blocks and m and not part.lstrip().startswith("#"):
                    out.append((f"{rel}:{n}", "vfkit " + m.group(1)))
    return out


def _argv(command: str) -> list[str] | None:
    """The arguments of a documented command line (None for one that names a command only or
    shows a placeholder: `vfkit render`, `vfkit simulate|study|...`)."""
    try:
        words = shlex.split(command, comments=True)
    except ValueError:
        words = command.split()
    words = words[1:]
    cut = next((i for i, w in enumerate(words) if w in (">", "2>", "|", "&", ">>") or w.startswith(">")), None)
    words = words[:cut]
    if any("|" in w or w in ("...", "…") for w in words):
        return None
    return words


def _placeholder_or_mention(why: str, *, inline: bool) -> bool:
    """A parser error that is no drift: a placeholder where a value goes (``--arm N``,
    ``vfkit COMMAND --help``), or, in prose, an option named without the rest of its
    command line (`vfkit demo --replay`, `vfkit why-vfi --config FILE`)."""
    if re.search(r"invalid (?:\w+ value|choice): '[A-Z][A-Z0-9_.]*'", why):
        return True
    return inline and ("the following arguments are required" in why or "expected one argument" in why)


def _parse(argv: list[str]) -> str | None:
    """None when the real parser takes ``argv``, else its error line."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            build_parser().parse_args(argv)
    except SystemExit as exc:
        if exc.code not in (0, None):
            return err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else f"exit {exc.code}"
    return None


def test_the_docs_show_command_lines():
    """The extraction is not vacuous: the README's own quick start is found."""
    found = [c for _, c in _command_lines()]
    assert any(c.startswith("vfkit reproduce --out out") for c in found), found[:5]
    assert len(found) > 40


def test_every_documented_command_line_parses():
    subcommands = set(next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices)
    bad = []
    inline = set(_command_lines(blocks=False))
    for where, command in _command_lines():
        argv = _argv(command)
        if argv is None:
            continue
        if len(argv) <= 1 or (len(argv) == 2 and argv[0] in ("ros2", "calibrate") and not argv[1].startswith("-")):
            # a command named in prose (`vfkit render`): the command exists
            if argv and argv[0] not in subcommands:
                bad.append(f"{where}: {command!r}: no command {argv[0]!r}")
            continue
        why = _parse(argv)
        if why is not None and not _placeholder_or_mention(why, inline=(where, command) in inline):
            bad.append(f"{where}: {command!r}: {why}")
    assert not bad, "documented command lines the parser refuses:\n" + "\n".join(bad)


# -- every default a --help text states is the option's ---------------------------------------


def _all_parsers() -> dict[str, argparse.ArgumentParser]:
    """'vfkit CMD [SUB]' -> its parser, nested sub-commands (ros2 run, calibrate base) too."""
    out: dict[str, argparse.ArgumentParser] = {}

    def walk(prefix: str, p: argparse.ArgumentParser) -> None:
        out[prefix] = p
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, q in a.choices.items():
                    walk(f"{prefix} {name}", q)

    walk("vfkit", build_parser())
    return out


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?"


def _stated_default(text: str) -> str | None:
    """What a help text says the default is: the word or number after 'default' ('default
    30', 'default: all', '(default off)'), or None when it says none."""
    m = re.search(r"\bdefault:?\s+([^\s,;()]+)", text)
    return m.group(1).rstrip(".:") if m else None


def _matches(stated: str, action: argparse.Action) -> bool:
    d = action.default
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        return stated.lower() in (("on", "true") if d else ("off", "false"))
    if re.fullmatch(_NUMBER, stated) and isinstance(d, (int, float)) and not isinstance(d, bool):
        return float(stated) == float(d)
    if re.fullmatch(_NUMBER, stated) and isinstance(d, str) and re.fullmatch(_NUMBER, d):
        return float(stated) == float(d)
    if isinstance(d, str):
        return stated.strip("'\"") == d or stated.lower() == d.lower()
    if d is None:  # "default: none", "default: all", "default: the ...": said in words
        return not re.fullmatch(_NUMBER, stated)
    return True  # a list or other default, described in words


def test_every_default_a_help_text_states_is_the_code_default():
    wrong = []
    for prog, p in _all_parsers().items():
        for a in p._actions:
            if not a.option_strings or isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
                continue
            stated = _stated_default(a.help or "")
            if stated is not None and not _matches(stated, a):
                wrong.append(f"{prog} {a.option_strings[-1]}: the help says 'default {stated}', the code's "
                             f"default is {a.default!r}")
    assert not wrong, "\n".join(wrong)


def test_a_wrong_stated_default_is_caught():
    """The check above is not vacuous: it sees a help text that misstates a default."""
    p = argparse.ArgumentParser()
    a = p.add_argument("--jobs", type=int, default=1, help="worker processes (default 2)")
    b = p.add_argument("--quiet", action="store_true", help="no bar (default on)")
    c = p.add_argument("--preset", default="A3", help="the preset (default A2)")
    assert not any(_matches(_stated_default(x.help or "") or "", x) for x in (a, b, c))


def test_the_log_every_default_is_the_simulators():
    from vfkit.experiments.commands import LOG_EVERY_DEFAULT
    from vfkit.teleop.record import BULK_LOG_EVERY

    assert LOG_EVERY_DEFAULT == BULK_LOG_EVERY, "vfkit study/experiment --log-every's default is not BULK_LOG_EVERY"


def test_the_start_pose_tolerances_are_the_documented_ones():
    from vfkit.workspace import START_ANGLE_TOL_RAD, START_TIP_TOL_M

    text = "\n".join(_section(ROOT / "docs" / "toml.md", "## The workspace table"))
    assert START_TIP_TOL_M == 1e-7 and "within 0.1 µm" in text, "docs/toml.md: the IK's tip tolerance"
    assert START_ANGLE_TOL_RAD == 1e-6 and "within 1 µrad" in text, "docs/toml.md: the IK's angle tolerance"


def test_every_objective_type_is_documented_with_the_keys_it_takes():
    """docs/toml.md's objectives table: a row per registered type, its keys those of the
    type's constructor in the TOML spelling (``*_m`` as ``*_mm``; ``KEY_deg`` for an angle)."""
    import inspect

    from vfkit.objectives import OBJECTIVE_TYPES

    rows = {}
    for line in _section(ROOT / "docs" / "toml.md", "## Objectives: `[[NAME.objectives]]`"):
        cells = line.split("|")
        if len(cells) > 4 and re.fullmatch(r"\s*`\w+`\s*", cells[1]):
            rows[cells[1].strip(" `")] = set(re.findall(r"`(\w+)`", cells[3]))
    assert set(rows) == set(OBJECTIVE_TYPES), (
        f"docs/toml.md, '## Objectives': rows {sorted(rows)}, registered types {sorted(OBJECTIVE_TYPES)}"
    )
    for name, cls in OBJECTIVE_TYPES.items():
        params = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
        expected = {p[:-2] + "_mm" if p.endswith("_m") else p for p in params}
        missing = sorted(expected - rows[name])
        extra = sorted(k for k in rows[name] - expected if not (k.endswith("_deg") and k[:-4] in expected))
        assert not missing, f"docs/toml.md, '## Objectives', {name}: no key(s) {missing} ({cls.__name__} takes them)"
        assert not extra, f"docs/toml.md, '## Objectives', {name}: key(s) {extra}, which {cls.__name__} does not take"


def test_every_key_table_of_the_loaders_has_a_documented_section():
    """A new key table in a loader (say a ``_SERVO_KEYS`` for ``[workspace.R1.servo]``) needs
    its section in the docs and its line in ``_loader_tables`` above, or this says which."""
    from vfkit.ros2 import config as ros2
    from vfkit.sweep import spec
    from vfkit.workspace import keys as w

    mapped = {name.split(" ")[0] for name, *_ in _loader_tables()}
    mapped |= {"vfkit.sweep.spec.DESIGN_KEYS"}  # test_the_sweep_design_and_its_distributions_...
    found = {f"{mod.__name__}.{n}" for mod in (w, ros2, spec) for n in vars(mod)
             if re.fullmatch(r"_?([A-Z][A-Z0-9_]*_)?KEYS", n) and isinstance(getattr(mod, n), (set, frozenset, tuple))}
    assert {"vfkit.workspace.keys._ARM_KEYS", "vfkit.ros2.config._KEYS", "vfkit.sweep.spec.TOP_KEYS"} <= found, found
    unmapped = sorted(found - mapped)
    assert not unmapped, (
        f"key tables without a documented section: {unmapped}; give each a section (docs/toml.md or "
        "docs/sweep.md) with a key table and a line in tests/test_docs_drift.py::_loader_tables"
    )
