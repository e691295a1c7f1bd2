"""A damaged user file is refused in one line naming the file and what is wrong, with a
non-zero exit and no traceback: trial logs (.npz and the .json beside
them) for `vfkit export`, `vfkit render` and `vfkit demo --replay`; master CSVs; STL and OBJ
meshes; TOML files."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from vfkit.cli import main
from vfkit.errors import ConfigError, InputFormatError
from vfkit.fileio import read_json, read_npz
from vfkit.mjscene import load_mesh
from vfkit.sim.master_csv import OPTIONAL, REQUIRED, read_master_csv
from vfkit.viz.trial_log import load_trial_log, save_trial_log

#: (command, the arguments after the log) reading a trial log
LOG_COMMANDS = {
    "export": lambda log, tmp: ["export", str(log), "--to", str(tmp / "x.mcap")],
    "render": lambda log, tmp: ["render", str(log), "--out", str(tmp / "x.gif"), "--quiet"],
    "demo --replay": lambda log, tmp: ["demo", "--replay", str(log), "--port", "0"],
}


def _good_log(path: Path) -> Path:
    t = np.linspace(0.0, 1.0, 200)
    q = np.tile(np.linspace(-0.2, 0.2, 12), (200, 1))
    save_trial_log(path, t=t, q=q, preset="A3", tip1=np.zeros((200, 3)))
    return path


def _damaged_logs(tmp: Path) -> dict[str, tuple[Path, str]]:
    """name: (file, a phrase its refusal must hold)."""
    good = _good_log(tmp / "good.npz").read_bytes()
    truncated = tmp / "truncated.npz"
    truncated.write_bytes(good[: len(good) // 2])
    text = tmp / "text.npz"
    text.write_text("t,q\n0.0,0.1\n")
    return {"truncated": (truncated, "truncated or damaged"), "text": (text, "not a readable .npz file")}


def _one_line(err: str, path: Path, phrase: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err, err
    assert lines[0].startswith("vfkit: error: ") and str(path) in lines[0] and phrase in lines[0], err


# -- trial logs: the three commands, as a user runs them --------------------------------------


@pytest.mark.parametrize("command", list(LOG_COMMANDS))
@pytest.mark.parametrize("kind", ["truncated", "text"])
def test_a_damaged_log_is_refused_in_one_line_by_the_cli(tmp_path, command, kind):
    path, phrase = _damaged_logs(tmp_path)[kind]
    r = subprocess.run(
        [sys.executable, "-m", "vfkit.cli", *LOG_COMMANDS[command](path, tmp_path)],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode != 0
    _one_line(r.stderr, path, phrase)
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "x.gif").exists()


def _npz_bytes(arrays: dict[str, np.ndarray], compression: int = zipfile.ZIP_STORED) -> bytes:
    import io

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=compression) as zf:
        for k, a in arrays.items():
            with zf.open(f"{k}.npy", "w") as f:
                np.lib.format.write_array(f, a, allow_pickle=True)
    return buf.getvalue()


def _more_damage(tmp: Path) -> dict[str, tuple[Path, str]]:
    good = _good_log(tmp / "good.npz").read_bytes()
    out: dict[str, tuple[Path, str]] = {}

    def put(name: str, data: bytes, phrase: str) -> None:
        p = tmp / f"{name}.npz"
        p.write_bytes(data)
        out[name] = (p, phrase)

    put("empty", b"", "the file is empty (0 bytes)")
    flipped = bytearray(good)
    i = good.index(b"t.npy") + 200  # inside t's deflated data
    flipped[i : i + 8] = b"\xff" * 8
    put("flipped_bytes", bytes(flipped), "array 't' is damaged")
    rng = np.random.default_rng(0)
    deflated = _npz_bytes({"t": np.linspace(0, 1, 500), "q": rng.normal(size=(500, 12))}, zipfile.ZIP_DEFLATED)
    d = bytearray(deflated)
    j = deflated.index(b"q.npy") + 300
    d[j : j + 40] = bytes(range(40))
    put("bad_deflate", bytes(d), "array 'q' is damaged")
    put("pickled", _npz_bytes({"t": np.array([object(), 1], dtype=object)}), "Python objects (pickled)")
    import io

    npy = io.BytesIO()
    np.save(npy, np.zeros(3))
    put("npy", npy.getvalue(), "a single .npy array")
    put("gzip", b"\x1f\x8b\x08\x00" + b"\x00" * 40, "a compressed file")
    put("binary", bytes(range(256)), "binary data")
    put("strings", _npz_bytes({"t": np.array(["a", "b"]), "q": np.zeros((2, 12))}), "array 't' holds <U1 values")
    return out


def test_every_kind_of_damage_is_one_input_format_error(tmp_path, capsys):
    for name, (path, phrase) in _more_damage(tmp_path).items():
        with pytest.raises(InputFormatError) as e:
            load_trial_log(path)
            pytest.fail(f"{name} was read")
        assert str(path) in str(e.value) and phrase in str(e.value), (name, str(e.value))
        assert "line 0" not in str(e.value)  # a binary file has no lines
        for command, argv in LOG_COMMANDS.items():
            if command == "demo --replay" and name != "flipped_bytes":
                continue  # the same reader (load_trial_log), and a slower import
            assert main(argv(path, tmp_path)) == 2, (name, command)
            _one_line(capsys.readouterr().err, path, phrase)


def test_every_cut_of_a_log_is_refused_not_raised(tmp_path):
    good = _good_log(tmp_path / "good.npz").read_bytes()
    p = tmp_path / "cut.npz"
    for n in np.linspace(0, len(good) - 1, 60).astype(int):
        p.write_bytes(good[:n])
        with pytest.raises(InputFormatError):
            load_trial_log(p)
    p.write_bytes(good)
    assert load_trial_log(p).q.shape == (200, 12)


def test_a_damaged_json_beside_a_log_is_refused_not_ignored(tmp_path, capsys):
    log = _good_log(tmp_path / "trial.npz")
    js = tmp_path / "trial.json"
    for text, phrase in (
        ('{"preset": {"name": "A3", ', "not valid JSON"),  # cut short
        ("", "the file is empty"),
        ("[1, 2]", "a JSON object is needed"),
    ):
        js.write_text(text)
        with pytest.raises(InputFormatError, match=phrase):
            load_trial_log(log)
        assert main(LOG_COMMANDS["export"](log, tmp_path)) == 2
        _one_line(capsys.readouterr().err, js, phrase)
    js.write_bytes(b"\xff\xfe{}")
    with pytest.raises(InputFormatError, match="not UTF-8"):
        read_json(js)


def test_read_npz_reads_a_good_file_whole(tmp_path):
    log = _good_log(tmp_path / "good.npz")
    a = read_npz(log)
    assert set(a) == {"t", "q", "preset", "tip1"} and a["q"].shape == (200, 12)


# -- master CSVs ------------------------------------------------------------------------------


def _csv_text(n: int = 5) -> str:
    rows = [",".join([f"{0.01 * k}"] + ["0", "0", "0", "1", "0", "0", "0"] * 2 + ["0", "0"]) for k in range(n)]
    return ",".join(REQUIRED + OPTIONAL) + "\n" + "\n".join(rows) + "\n"


def test_damaged_master_csvs_are_refused_with_the_line(tmp_path, capsys):
    good = _csv_text().encode()
    cases = {
        "binary.csv": (b"\x89PNG\r\n\x1a\n" + bytes(range(256)), 1, "is not UTF-8 text"),
        "latin1.csv": (good + "0.5,\xe9\n".encode("latin-1"), 7, "is not UTF-8 text"),
        "nul.csv": (good[:200] + b"\x00\x00\x00" + good[200:], good[:200].count(b"\n") + 1, "a NUL byte"),
        "cut.csv": (good[: len(good) - 30], 6, "fields, the header has 17"),
        "huge_field.csv": (b't,"' + b"x" * 200_000 + b'"\n', 1, "not a CSV row"),
    }
    for name, (data, line, phrase) in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(InputFormatError) as e:
            read_master_csv(p)
        assert e.value.path == str(p) and e.value.line == line and phrase in e.value.reason, (name, e.value)
        argv = ["simulate", "--preset", "A3", "--master-csv", str(p), "--out", str(tmp_path / "o")]
        assert main(argv) == 2
        _one_line(capsys.readouterr().err, p, phrase)
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + good)  # as Excel writes UTF-8: accepted
    assert len(read_master_csv(bom).t) == 5


# -- meshes -----------------------------------------------------------------------------------


def _binary_stl(n_declared: int, n_written: int) -> bytes:
    tri = struct.pack("<12fH", 0, 0, 1, 0, 0, 0, 0.01, 0, 0, 0, 0.01, 0, 0)
    return b"\0" * 80 + struct.pack("<I", n_declared) + tri * n_written


def test_damaged_meshes_are_refused_naming_the_file(tmp_path, capsys):
    cases = {
        "cut.stl": (_binary_stl(10, 3), "its header counts 10 triangles"),
        "tiny.stl": (b"hello\n", "too short for a binary STL"),
        "empty.obj": (b"", "the file is empty"),
        "binary.obj": (bytes(range(256)) * 4, "a NUL byte"),
        "bad_vertex.stl": (
            b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex a b c\nvertex 0 1 0\n", "not an STL vertex"
        ),
        "cut_facet.stl": (b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n", "not 3 per facet"),
        "short_vertex.obj": (b"v 0 0 0\nv 1 0\n", "not an OBJ vertex or face line"),
        "bad_index.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "uses vertex 9, the file has 3 vertices"),
        "nan.obj": (b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "is not finite"),
        "no_faces.obj": (b"v 0 0 0\nv 1 0 0\n", "no triangles"),
    }
    csv = tmp_path / "m.csv"
    csv.write_text(_csv_text())
    for name, (data, phrase) in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(InputFormatError) as e:
            load_mesh(p)
        assert str(p) in str(e.value) and phrase in str(e.value), (name, str(e.value))
        argv = ["simulate", "--preset", "A3", "--master-csv", str(csv), "--out", str(tmp_path / "o"),
                "--anatomy-mesh", str(p)]
        assert main(argv) == 2
        _one_line(capsys.readouterr().err, p, phrase)
    ok = tmp_path / "ok.stl"
    ok.write_bytes(_binary_stl(2, 2))
    v, f = load_mesh(ok)
    assert v.shape == (6, 3) and f.shape == (2, 3)


def test_a_damaged_mesh_is_refused_in_one_line_by_the_cli(tmp_path):
    csv = tmp_path / "m.csv"
    csv.write_text(_csv_text())
    mesh = tmp_path / "cut.stl"
    mesh.write_bytes(_binary_stl(100, 7))
    r = subprocess.run(
        [sys.executable, "-m", "vfkit.cli", "simulate", "--preset", "A3", "--master-csv", str(csv),
         "--out", str(tmp_path / "o"), "--anatomy-mesh", str(mesh)],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 2
    _one_line(r.stderr, mesh, "truncated or damaged")


# -- TOML -------------------------------------------------------------------------------------


def test_damaged_toml_is_refused_in_one_line(tmp_path, capsys):
    for name, data, phrase in (
        ("binary.toml", bytes(range(256)), "UTF-8 text"),
        ("cut.toml", b"[A3]\nr_max_mm = ", "valid TOML"),
    ):
        p = tmp_path / name
        p.write_bytes(data)
        assert main(["presets", "--config", str(p)]) == 2
        _one_line(capsys.readouterr().err, p, phrase)
        with pytest.raises(ConfigError):
            from vfkit.fileio import read_toml

            read_toml(p)


def test_the_record_of_a_log_that_json_cannot_hold_is_refused(tmp_path):
    """A .json whose record has the wrong types is refused by its field (not a traceback)."""
    log = _good_log(tmp_path / "trial.npz")
    (tmp_path / "trial.json").write_text(json.dumps({"workspace": {"robots": 5}}))
    with pytest.raises((InputFormatError, ConfigError)):
        load_trial_log(log)
