"""An --out that holds results is never written over without --resume or --force; a trial
cut short is kept as LOG.partial.* and never counted; --resume says what it kept."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from vfkit import cli
from vfkit.errors import RunInterruptedError

TINY = ["--operators", "1", "--trials", "1"]


def _one_error_line(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln]
    assert len(err) == 1, err
    return err[0]


# (command line, a file of that command's results in --out)
def _commands(tmp_path: Path) -> list[tuple[list[str], str]]:
    spec = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "tiny.toml"
    return [
        (["study", *TINY], "trials.csv"),
        (["experiment", "--trials", "1"], "logs/B1_expert_t1.result.json"),
        (["reproduce"], "study/summary.json"),
        (["sweep", str(spec)], "trials.parquet"),
        (["simulate", "--preset", "A3", "--master-csv", str(tmp_path / "m.csv")], "metrics.json"),
        (["why-vfi", "--duration-s", "1"], "why_vfi.json"),
        (["stress", "--steps", "100", "--jobs", "1"], "summary.json"),
    ]


def test_every_command_refuses_an_out_with_results(tmp_path, capsys):
    for args, result in _commands(tmp_path):
        out = tmp_path / f"out_{args[0]}"
        (out / result).parent.mkdir(parents=True, exist_ok=True)
        (out / result).write_text("{}")
        (out / "notes.txt").write_text("mine")
        assert cli.main([args[0], "--out", str(out), *args[1:]]) == 2, args
        line = _one_error_line(capsys)
        assert line.startswith(f"vfkit: error: --out = '{out}'"), line
        assert Path(result).name in line or "1 file in " in line, line
        assert "--force" in line
        assert ("--resume" in line) == (args[0] not in ("simulate", "why-vfi", "stress")), line
        assert (out / result).read_text() == "{}" and (out / "notes.txt").is_file()  # nothing touched


def test_resume_and_force_together_are_refused(tmp_path, capsys):
    out = tmp_path / "o"
    assert cli.main(["study", "--out", str(out), *TINY, "--resume", "--force"]) == 2
    assert "--resume/--force" in _one_error_line(capsys)


def test_an_out_without_results_is_used_as_it_is(tmp_path):
    from vfkit.outdir import prepare_out

    out = tmp_path / "o"
    assert prepare_out(out, "study") == []  # missing
    out.mkdir()
    (out / "my.toml").write_text("[A3]\n")
    (out / "logs").mkdir()
    assert prepare_out(out, "study") == []  # only the user's files, an empty logs/


def test_force_replaces_only_the_commands_own_files(tmp_path):
    out = tmp_path / "o"
    (out / "logs").mkdir(parents=True)
    old = ["trials.csv", "summary.json", "loop_paths.png", "logs/A2_naive9_t7.npz", "logs/A2_naive9_t7.json",
           "logs/A2_naive9_t7.result.json"]
    for f in old:
        (out / f).write_text("old")
    (out / "notes.txt").write_text("mine")
    (out / "logs" / "README").write_text("mine too")
    assert cli.main(["study", "--out", str(out), *TINY, "--conditions", "A2", "--force"]) == 0
    assert not (out / "logs" / "A2_naive9_t7.npz").exists() and not (out / "logs" / "A2_naive9_t7.json").exists()
    assert (out / "notes.txt").read_text() == "mine" and (out / "logs" / "README").is_file()
    with open(out / "trials.csv") as fh:
        assert [r["condition"] for r in csv.DictReader(fh)] == ["A2"]
    logs = sorted(p.name for p in (out / "logs").iterdir())
    assert logs == ["A2_naive1_t1.json", "A2_naive1_t1.npz", "A2_naive1_t1.result.json", "README"]


def test_force_in_reproduce_clears_each_part(tmp_path):
    from vfkit.outdir import prepare_out

    out = tmp_path / "r"
    for f in ("report.md", "study/trials.csv", "study/logs/A1_naive1_t1.npz", "sweep/parts/part-0.jsonl",
              "sweep/trials.parquet", "study/mine.txt"):
        (out / f).parent.mkdir(parents=True, exist_ok=True)
        (out / f).write_text("old")
    assert len(prepare_out(out, "reproduce", force=True)) == 5
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == ["study", "study/mine.txt"]


def _interrupt_after(monkeypatch, blocks: int, when=lambda: True) -> None:
    """A trial raises KeyboardInterrupt (as Ctrl-C would, seen when a compiled block of up to
    1000 steps returns) after ``blocks`` blocks run while ``when()`` holds."""
    import vfkit.sim.compiled as compiled

    real = compiled.run_block
    calls = {"n": 0}

    def counting(*a):
        out = real(*a)
        if when():
            calls["n"] += 1
            if calls["n"] == blocks:
                raise KeyboardInterrupt
        return out

    monkeypatch.setattr(compiled, "run_block", counting)


def test_a_trial_cut_short_is_partial_and_resume_says_what_it_kept(tmp_path, monkeypatch, capsys):
    from vfkit.experiments.study import run_study

    out = tmp_path / "s"
    logs = out / "logs"
    # operator 1, block 1 of the Latin square of A1, A2 runs A1 then A2: cut A1 short
    _interrupt_after(monkeypatch, 1)
    with pytest.raises(RunInterruptedError):
        run_study(out, operators=1, trials=1, conditions=("A1", "A2"), figures=False)
    monkeypatch.undo()
    names = sorted(p.name for p in logs.iterdir())
    assert names == ["A1_naive1_t1.partial.json", "A1_naive1_t1.partial.npz"], names
    meta = json.loads((logs / "A1_naive1_t1.partial.json").read_text())
    assert meta["partial"] is True and meta["stopped_by"] == "KeyboardInterrupt" and meta["completed"] is False
    assert not (out / "trials.csv").exists()

    args = ["study", "--out", str(out), *TINY, "--conditions", "A1,A2"]
    assert cli.main(args) == 2  # a partial log is a result too: refused without --resume / --force
    assert "--resume" in _one_error_line(capsys)

    # the next run finishes A1, then is cut short 200 steps into A2
    _interrupt_after(monkeypatch, 1, when=(logs / "A1_naive1_t1.result.json").is_file)
    assert cli.main([*args, "--resume"]) == 130
    err = capsys.readouterr().err
    assert "kept 0, running 2 (1 of them cut short before)" in err, err
    assert (logs / "A1_naive1_t1.result.json").is_file() and (logs / "A2_naive1_t1.partial.npz").is_file()
    assert not (logs / "A1_naive1_t1.partial.npz").exists()  # the finished run replaced it
    monkeypatch.undo()

    assert cli.main([*args, "--resume"]) == 0
    err = capsys.readouterr().err
    assert "kept 1, running 1 (1 of them cut short before)" in err, err
    assert "2/2" in err  # the bar started at 1 (one trial run: it ends at 2 of 2)
    with open(out / "trials.csv") as fh:
        assert [r["condition"] for r in csv.DictReader(fh)] == ["A1", "A2"]
    assert not list(logs.glob("*.partial.*"))


def test_resume_starts_the_bar_at_what_it_kept(tmp_path, capsys):
    from vfkit.experiments.study import run_study

    class Bar:
        total = None

        def __init__(self):
            self.calls = []

        def update(self, n=1):
            self.calls.append(n)

    out = tmp_path / "s"
    run_study(out, operators=1, trials=1, conditions=("A2",), figures=False)
    bar = Bar()
    run_study(out, operators=1, trials=1, conditions=("A2",), figures=False, resume=True, progress=bar)
    assert bar.calls == [1]
    assert "kept 1, running 0" in capsys.readouterr().err


def test_every_folder_command_refuses_an_out_that_is_a_file_before_it_starts(tmp_path, capsys):
    """One line naming --out, exit 2, and no progress bar or file written first."""
    for args, _ in _commands(tmp_path):
        out = tmp_path / f"{args[0]}_existing.txt"
        out.write_text("mine")
        assert cli.main([args[0], "--out", str(out), *args[1:]]) == 2, args
        line = _one_error_line(capsys)  # one line on stderr: no bar was started
        assert line == f"vfkit: error: --out = '{out}' is not allowed: a folder ({out} is a file: give another --out)"
        assert out.read_text() == "mine"


def _file_commands(tmp_path: Path, out: Path) -> dict[str, tuple[list[str], str]]:
    """A command that writes one file -> (its command line with the file, the option)."""
    log = tmp_path / "bad.npz"  # refused only after the output was checked
    log.write_bytes(b"not a log")
    poses = tmp_path / "poses.csv"
    poses.write_text("x_mm\n1\n")
    return {
        "render": (["render", str(log), "--out", str(out.with_suffix(".gif")), "--quiet"], "--out"),
        "export": (["export", str(log), "--to", str(out.with_suffix(".mcap"))], "--to"),
        "calibrate": (["calibrate", "pivot", str(poses), "--out", str(out.with_suffix(".toml"))], "--out"),
    }


def test_the_file_commands_refuse_an_existing_file_without_force_in_the_same_words(tmp_path, capsys):
    for name, (args, option) in _file_commands(tmp_path, tmp_path / f"old_{tmp_path.name}").items():
        target = Path(args[args.index(option) + 1])
        target.write_text("mine")
        if name == "calibrate":  # calibrate checks its file once the calibration is computed
            from test_calibrate import pivot_data, write_poses

            write_poses(Path(args[2]), *pivot_data(3, tip=np.array([0.0, 0.0, 0.25])))
        assert cli.main(args) == 2, name
        line = _one_error_line(capsys)
        assert line.startswith(f"vfkit: error: {option} = '{target}' is not allowed: a file that does not exist yet "
                               "(it does: rerun with "), line
        assert line.endswith(f"--force to replace it, or give another {option})"), line
        assert target.read_text() == "mine"
        if name != "calibrate":  # with --force the file passes and the bad log is what is refused
            assert cli.main([*args, "--force"]) == 2
            line = _one_error_line(capsys)
            assert "does not exist yet" not in line and "bad.npz" in line, line
