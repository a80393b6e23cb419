import json
import os
import subprocess
import sys

import pytest


def run_cli(*args, cwd):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "seqmarl", *args], capture_output=True, text=True, cwd=cwd, env=env)


def test_train_writes_run_folder_and_summary(tmp_path):
    result = run_cli(
        "train",
        "--algo",
        "dqn",
        "--env",
        "matrix-table1",
        "-n",
        "600",
        "-f",
        "logs",
        "-params",
        "learning_starts:100",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    run_dir = tmp_path / "logs" / "dqn" / "matrix-table1_1"
    assert sorted(p.name for p in run_dir.iterdir()) == [
        "command.txt",
        "config.yml",
        "matrix-table1.zip",
        "summary.json",
    ]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["sub_steps"] == 600 and summary["real_steps"] == 300
    assert summary["matrix_optimum"] == 10.0
    assert "learning_starts: 100" in (run_dir / "config.yml").read_text()


@pytest.mark.parametrize(
    "args, match",
    [
        (["--env", "matrix-tabel1"], "Unknown environment id"),
        (["-params", "learning_rate"], "key:value"),
        (["-params", "not_a_param:1"], "does not accept"),
        (["--env", "nosuchmodule:factory"], "Cannot import"),
    ],
)
def test_bad_input_is_one_line_with_exit_code_2(tmp_path, args, match):
    result = run_cli("train", "--algo", "dqn", "-n", "10", *args, cwd=tmp_path)
    assert result.returncode == 2
    assert match in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
