"""The command lines, run as a user runs them: in a subprocess, through the installed scripts."""

import subprocess
import sys
from pathlib import Path

import pytest

from autoserl.cli import main
from benchmark.kinematic import record_demo

BIN = Path(sys.executable).parent


def run(*args):
    return subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True,
                          timeout=120)


def test_interventions_table_and_plot(tmp_path):
    out = run("autoserl-bench", "interventions", "--plot", str(tmp_path / "iv.png"))
    assert out.returncode == 0, out.stderr
    def rows(policy):
        lines = [line for line in out.stdout.splitlines() if line.startswith(policy)]
        assert len(lines) == 4  # one row per setting
        return {line[24:37].strip(): line.split()[-5:] for line in lines}

    jam = rows("push down, 3 mm off")
    assert jam["autoserl"][0] == "1/1"  # recovery frees the jam
    assert jam["no recovery"][0] == "0/1"
    assert jam["off"][0] == "0/1"
    # a policy that can only push in at the end is carried there by the interventions
    end = rows("last push only")
    assert end["autoserl"][0] == "1/1" and end["off"][0] == "0/1"
    assert (tmp_path / "iv.png").stat().st_size > 10_000


def test_interventions_rows_play_the_episodes_asked_for():
    out = run("autoserl-bench", "interventions", "--episodes", "2")
    assert out.returncode == 0, out.stderr
    assert "each row: 2 episodes" in out.stdout
    row = next(line for line in out.stdout.splitlines() if line.startswith("standing still"))
    assert row.split()[3] in {"0/2", "1/2", "2/2"}
    out = run("autoserl-bench", "interventions", "--episodes", "0")
    assert out.returncode != 0 and "--episodes must be >= 1" in out.stderr


def test_demo_info_and_errors(tmp_path):
    path = record_demo().save(tmp_path / "demo.npz")
    out = run("autoserl", "demo", "info", str(path))
    assert out.returncode == 0 and "recover points  rp0=" in out.stdout
    out = run("autoserl", "demo", "set-recover-points", str(path), "9", "3")
    assert out.returncode == 2 and "rp0 < rp1" in out.stderr and "Traceback" not in out.stderr
    out = run("autoserl", "demo", "set-recover-points", str(path), "3", "9")
    assert out.returncode == 0
    from autoserl.demo import Demonstration
    assert Demonstration.load(path).recover_points == (3, 9)
    bad = tmp_path / "bad.npz"
    bad.write_text("not a demo")
    out = run("autoserl", "demo", "info", str(bad))
    assert out.returncode == 2 and "not an .npz archive" in out.stderr


def test_help_lists_commands():
    out = run("autoserl-bench", "--help")
    assert out.returncode == 0 and "interventions" in out.stdout
    out = run("autoserl-bench", "no-such-command")
    assert out.returncode == 2 and "invalid choice" in out.stderr


def test_plot_overlays_several_runs_and_asks_where_to_write_it(tmp_path):
    results = Path(__file__).resolve().parents[1] / "docs" / "results" / "critics10_updates8"
    runs = [str(results / name)
            for name in ("usb_seed50_avx2_10346", "usb_seed51_avx2_10505")]
    out = run("autoserl", "plot", *runs)
    assert out.returncode == 2 and "name the PNG to write with -o" in out.stderr
    out = run("autoserl", "plot", *runs, "--label", "seed 50", "--budget", "5000")
    assert out.returncode == 2 and "name the PNG" in out.stderr
    out = run("autoserl", "plot", *runs, "--label", "seed 50", "-o", str(tmp_path / "o.png"))
    assert out.returncode == 2 and "1 labels for 2 run directories" in out.stderr
    out = run("autoserl", "plot", *runs, "--budget", "-5", "-o", str(tmp_path / "o.png"))
    assert out.returncode == 2 and "budget must be a positive number of env steps, got -5" in (
        out.stderr)
    assert not (tmp_path / "o.png").exists()
    out = run("autoserl", "plot", *runs, "--budget", "5000", "-o", str(tmp_path / "o.png"))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "o.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize("options,message", [
    ('{"bogus": 1}', "make_env('kinematic_insertion'): unknown option 'bogus'; valid options: "
                     "config, start_offset"),
    ("[1]", "--env-options must be a JSON object of make_env options such as "
            "'{\"clutter\": false}', got a list"),
    ("{bad", "--env-options is not valid JSON (Expecting property name enclosed in double "
             "quotes, column 2)"),
    ('{"obs_mode": "image"}', "--env-options: obs_mode is not an env option here; pass --obs "
                              "image to `autoserl train` instead"),
])
def test_train_names_a_bad_env_option_and_writes_no_run(tmp_path, capsys, options, message):
    run_dir = tmp_path / "run"
    assert main(["train", "--task", "kinematic_insertion", "--steps", "5", "--run-dir",
                 str(run_dir), "--env-options", options, "--no-progress"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"autoserl: error: {message}")
    assert not (run_dir / "run_config.json").exists()


def test_resume_names_a_run_config_that_is_not_json(tmp_path, capsys):
    (tmp_path / "run_config.json").write_text('{"task": "kinematic_insertion", ')
    assert main(["train", "--run-dir", str(tmp_path), "--resume", "--no-progress"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line == (f"autoserl: error: {tmp_path / 'run_config.json'} is not valid JSON "
                    "(Expecting property name enclosed in double quotes, line 1): the run's "
                    "settings cannot be read; restore the file (`autoserl train` writes it at "
                    "the start of a run) or start a new --run-dir")


@pytest.mark.parametrize("program", ["autoserl", "autoserl-bench"])
def test_every_subcommand_has_a_row_in_the_readme_commands_table(program):
    import argparse

    from autoserl.cli import build_parser as autoserl_parser
    from benchmark.cli import build_parser as bench_parser

    parser = {"autoserl": autoserl_parser, "autoserl-bench": bench_parser}[program]()
    (subparsers,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    table = readme.split("## Commands", 1)[1].split("\n## ", 1)[0]
    missing = [name for name in subparsers.choices if f"`{program} {name}" not in table]
    assert not missing, f"README's Commands table has no row for {program} {missing}"
