"""Config fuzzing: random bad TOML preset files are refused with a ConfigError naming the
field (never another exception type), and ``vfkit presets --config bad.toml`` exits 2 with a
one-line message and no traceback."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from dataclasses import fields
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vfkit import cli
from vfkit.errors import ConfigError
from vfkit.presets import PRESETS, Preset, load_presets

SRC = str(Path(__file__).resolve().parents[1] / "src")
TYPES = {f.name: str(f.type) for f in fields(Preset) if f.name != "name"}
FLOATS = sorted(k for k, t in TYPES.items() if t in ("float", "<class 'float'>"))
BOOLS = sorted(k for k, t in TYPES.items() if t in ("bool", "<class 'bool'>"))
STRS = sorted(k for k, t in TYPES.items() if t in ("str", "<class 'str'>"))
KNOWN = set(TYPES)
SETTINGS = settings(
    max_examples=150, derandomize=True, deadline=None, database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _f(x: float) -> str:
    s = repr(float(x))
    return {"inf": "inf", "-inf": "-inf", "nan": "nan"}.get(s, s)


not_a_number = st.sampled_from(['"12"', "true", "false", "[1.0, 2.0]", "{ a = 1 }", "1979-05-27", "nan",
                                "inf", "-inf", '""'])
not_a_bool = st.sampled_from(["1", "0", '"true"', "1.0", "[true]", "{ b = true }", "2024-01-01T00:00:00"])
not_a_str = st.sampled_from(["1", "2.5", "true", "[\"a\"]", "{ s = \"x\" }"])


def _range_bad() -> st.SearchStrategy[tuple[str, str, set[str]]]:
    """(key, TOML value, fields the error may name): numbers of the right type, out of range."""
    neg = st.floats(max_value=-1e-9, allow_nan=False, allow_infinity=False, min_value=-1e12)
    nonpos = st.one_of(neg, st.just(0.0))
    opts = []
    for k in ("alpha", "beta", "gamma"):
        opts.append(st.tuples(st.just(k), st.one_of(neg, st.floats(1.0 + 1e-9, 1e9)).map(_f), st.just({k})))
    for k in ("eta", "eta_d", "eta_rcm", "eta_guide", "damping", "eta_f", "eta_v"):
        opts.append(st.tuples(st.just(k), neg.map(_f), st.just({k})))
    for k in ("motion_scaling", "q_dot_max", "force_limit_n", "r_min_mm", "r_max_mm", "r_guide_mm",
              "d_safe_rcm_mm"):
        opts.append(st.tuples(st.just(k), nonpos.map(_f), st.just({k})))
    opts += [
        st.tuples(st.just("joint_limit_gain"), st.one_of(nonpos, st.floats(1000.001, 1e9)).map(_f),
                  st.just({"joint_limit_gain"})),
        st.tuples(st.just("margin_mm"), st.one_of(neg, st.floats(0.500001, 1e6)).map(_f), st.just({"margin_mm"})),
        st.tuples(st.just("r_max_mm"), st.floats(1e-6, 10.0).map(_f), st.just({"r_max_mm", "r_guide_mm"})),
        st.tuples(st.just("r_min_mm"), st.floats(10.0, 1e6).map(_f), st.just({"r_min_mm", "r_guide_mm"})),
        st.tuples(st.just("r_guide_mm"), st.one_of(st.floats(20.0, 1e6), st.floats(1e-6, 3.5)).map(_f),
                  st.just({"r_guide_mm"})),
        st.tuples(st.just("d_pi_min_mm"), st.floats(10.0, 1e6).map(_f), st.just({"d_pi_min_mm"})),
        st.tuples(st.just("d_pi_max_mm"), st.floats(-1e6, -8.0).map(_f), st.just({"d_pi_max_mm", "d_pi_min_mm"})),
        st.tuples(st.just("damping_reading"),
                  st.text("abcdefghijklmnopqrstuvwxyz_", min_size=0, max_size=12)
                  .filter(lambda s: s not in ("tracking", "literal")).map(lambda s: f'"{s}"'),
                  st.just({"damping_reading"})),
    ]
    return st.one_of(*opts)


def _type_bad() -> st.SearchStrategy[tuple[str, str, set[str]]]:
    return st.one_of(
        st.tuples(st.sampled_from(FLOATS), not_a_number).map(lambda kv: (kv[0], kv[1], {kv[0]})),
        st.tuples(st.sampled_from(BOOLS), not_a_bool).map(lambda kv: (kv[0], kv[1], {kv[0]})),
        st.tuples(st.sampled_from(STRS), not_a_str).map(lambda kv: (kv[0], kv[1], {kv[0]})),
    )


unknown_key = st.one_of(
    st.just("name"),
    st.from_regex(r"[a-z][a-z0-9_]{0,15}", fullmatch=True).filter(lambda k: k not in KNOWN | {"base"}),
).map(lambda k: (k, "1.0", {k}))

good_extras = st.lists(
    st.sampled_from([("eta_f", "40.0"), ("eta_v", "0.4"), ("force_limit_n", "2.0"), ("tgc", "true")]),
    max_size=3, unique=True,
)

table_names = st.one_of(st.sampled_from(sorted(PRESETS)), st.from_regex(r"[A-Z][A-Za-z0-9_]{0,8}", fullmatch=True))


@st.composite
def bad_files(draw: st.DrawFn) -> tuple[str, set[str]]:
    """(TOML text, acceptable ConfigError.field values)."""
    kind = draw(st.sampled_from(["range", "type", "unknown", "base", "not_table"]))
    name = draw(table_names)
    header = f"[{name}]\n" + ("" if name in PRESETS else 'base = "A3"\n')
    extras = "".join(f"{k} = {v}\n" for k, v in draw(good_extras))
    if kind == "not_table":
        value = draw(st.sampled_from(["5", '"A3"', "[1, 2]", "true"]))
        return f"{name} = {value}\n", {name}
    if kind == "base":
        bad = draw(st.one_of(
            st.from_regex(r"[A-Za-z0-9_]{1,8}", fullmatch=True).filter(lambda b: b not in PRESETS)
            .map(lambda b: f'"{b}"'),
            st.sampled_from(["[1]", '["A3"]', "{ x = 1 }", "5", "true", "2.5", "1979-05-27"]),
        ))
        return f"[{name}]\nbase = {bad}\n{extras}", {f"{name}.base"}
    key, value, ok = draw({"range": _range_bad(), "type": _type_bad(), "unknown": unknown_key}[kind])
    lines = [f"{key} = {value}\n"] + [ln + "\n" for ln in extras.splitlines() if not ln.startswith(key + " ")]
    order = draw(st.permutations(lines))
    return header + "".join(order), {f"{name}.{k}" for k in ok}


@SETTINGS
@given(case=bad_files())
def test_bad_preset_file_is_refused_naming_the_field(case: tuple[str, set[str]], tmp_path: Path) -> None:
    text, allowed_fields = case
    path = tmp_path / "bad.toml"
    path.write_text(text)
    tomllib.loads(text)  # the fuzzer writes valid TOML here: the refusal is about the values
    try:
        load_presets(path)
    except ConfigError as exc:
        # "FILE: [TABLE].field": the file, the table and the field
        assert exc.field.startswith(f"{path}: "), exc.field
        name = exc.field[len(f"{path}: ") :]
        table, _, key = name.lstrip("[").partition("]")
        plain = table + key  # "A3" + ".r_max_mm"
        assert plain in allowed_fields, (text, exc.field, allowed_fields)
        assert str(exc).startswith(exc.field) and "not allowed" in str(exc)
    else:
        pytest.fail(f"accepted a bad file:\n{text}")


def _is_bad_toml(text: str) -> bool:
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return True
    return False


@SETTINGS
@given(text=st.text(alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=80).filter(_is_bad_toml))
def test_malformed_toml_is_a_config_error_naming_the_file(text: str, tmp_path: Path) -> None:
    path = tmp_path / "garbage.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_presets(path)
    assert exc.value.field == str(path) and "valid TOML" in exc.value.allowed


@SETTINGS
@given(data=st.binary(min_size=1, max_size=60))
def test_arbitrary_bytes_never_crash_the_loader(data: bytes, tmp_path: Path) -> None:
    path = tmp_path / "bytes.toml"
    path.write_bytes(data)
    try:
        load_presets(path)
    except ConfigError as exc:
        # the file itself, or the file and one of its tables
        assert exc.field == str(path) or (
            exc.field.startswith(f"{path}: [") and exc.field[len(f"{path}: [") :].split("]")[0] in tomllib.loads(data.decode())
        )


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as exc:
        load_presets(tmp_path / "nope.toml")
    assert exc.value.field == str(tmp_path / "nope.toml")


def test_good_file_still_loads(tmp_path: Path) -> None:
    path = tmp_path / "good.toml"
    path.write_text('[A3]\nr_max_mm = 25.0\n[Mine]\nbase = "A2"\neta = 100\n')
    presets = load_presets(path)
    assert presets["A3"].r_max_mm == 25.0 and presets["Mine"].eta == 100 and presets["Mine"].shaft_shaft


# Found by this fuzzer: load_presets used to let these escape as TypeError and
# UnicodeDecodeError; fixed in the core, kept as a regression test.
@pytest.mark.parametrize(
    "data", [b"[A3]\nbase = [1]\n", b"[A3]\nbase = { x = 1 }\n", b"[A3]\nr_max_mm = 1 # \xff\xfe\n"],
    ids=["base-list", "base-table", "not-utf8"],
)
def test_known_core_bug_unhashable_base_or_bad_encoding(data: bytes, tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(data)
    with pytest.raises(ConfigError):
        load_presets(path)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[A3]\nr_max_mm = -1.0\n", "[A3].r_max_mm"),
        ("[A3]\nwarp_speed = 9\n", "[A3].warp_speed"),
        ("[A3]\nlvf = 1\n", "[A3].lvf"),
        ("[A3\n", "bad.toml"),
    ],
)
def test_cli_presets_with_bad_config_exits_2_with_a_clear_message(
    text: str, field: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    rc = cli.main(["presets", "--config", str(path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("vfkit: error: ") and field in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_cli_subprocess_bad_config_exit_code_and_no_traceback(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[A2]\nq_dot_max = 0\n")
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run(
        [sys.executable, "-m", "vfkit.cli", "presets", "--config", str(path)],
        capture_output=True, text=True, env=env, timeout=120,
    )
    assert p.returncode == 2, p.stderr
    assert "[A2].q_dot_max" in p.stderr and "a value > 0" in p.stderr and "Traceback" not in p.stderr
    assert p.stdout == ""
