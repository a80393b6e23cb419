"""Ctrl-C / SIGTERM during `seqmarl train`: at any moment, every file left is whole and loads,
and `enjoy` works or refuses in one line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from seqmarl import JointPolicy
from seqmarl.cli import main

ROOT = Path(__file__).resolve().parents[1]


def run_cli(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "seqmarl", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)  # fmt: skip


def check_run_folder(run: Path) -> None:
    """Every file of the run is complete: it loads (and no temporary file is left)."""
    assert run.is_dir()
    for path in run.iterdir():
        assert ".tmp" not in path.name, f"temporary file left: {path.name}"
        if path.suffix == ".zip":
            JointPolicy.load(path)
        elif path.suffix == ".npz":
            with np.load(path) as saved:
                assert len(saved["timesteps"]) == len(saved["results"])
        elif path.suffix == ".json":
            json.loads(path.read_text())
        elif path.suffix == ".yml":
            yaml.safe_load(path.read_text())


def enjoy_works_or_refuses_in_one_line(cwd: Path, env_id: str) -> None:
    result = run_cli(cwd, "enjoy", "--env", env_id, "--n-episodes", "2")
    if result.returncode != 0:
        assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr


@pytest.mark.parametrize("signals", [1, 2])
def test_a_signal_during_training(tmp_path, signals):
    (tmp_path / "ppo.yml").write_text(
        yaml.safe_dump({"matrix-climbing": {"n_envs": 4, "n_steps": 32, "batch_size": 64, "callbacks": [
            {"tests.interrupting.SignalAtStep": {"timestep": 512, "signals": signals}}]}})
    )  # fmt: skip
    result = run_cli(tmp_path, "train", "--env", "matrix-climbing", "-conf", "ppo.yml", "-n", "100000",
                     "--eval-freq", "100", "--save-freq", "256")  # fmt: skip
    assert result.returncode == 130, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "interrupted" in result.stderr
    run = tmp_path / "logs" / "ppo" / "matrix-climbing_1"
    check_run_folder(run)
    if signals == 1:  # stopped at the next step, saved, and said so
        summary = json.loads((run / "summary.json").read_text())
        assert summary["interrupted"] and summary["sub_steps"] < 100000
        assert (run / "matrix-climbing.zip").is_file()
    enjoy_works_or_refuses_in_one_line(tmp_path, "matrix-climbing")


@pytest.mark.parametrize("signals", [1, 2])
def test_a_signal_during_an_evaluation(tmp_path, signals):
    result = run_cli(tmp_path, "train", "--env", "tests.interrupting:InterruptingToy", "--env-kwargs",
                     "trigger:101", f"signals:{signals}", "--seed", "100", "-n", "100000", "--eval-freq", "200",
                     "--eval-episodes", "3")  # fmt: skip
    assert result.returncode == 130, result.stderr
    run = next((tmp_path / "logs" / "ppo").iterdir())
    check_run_folder(run)
    with np.load(run / "evaluations.npz") as saved:
        assert len(saved["timesteps"]) >= 1  # the evaluations before the interrupted one
    enjoy_works_or_refuses_in_one_line(tmp_path, "tests.interrupting:InterruptingToy")


@pytest.mark.parametrize("signals", [1, 2])
def test_a_signal_during_the_final_save(tmp_path, monkeypatch, signals):
    """In this process: the model's own save sends the signals, i.e. they arrive mid-write."""
    from stable_baselines3 import PPO

    from tests.interrupting import send

    original = PPO.save

    def interrupted_save(self, path, *args, **kwargs):
        if "matrix-climbing" in Path(path).name:  # the final model, not the best one
            send(signals)
        return original(self, path, *args, **kwargs)

    monkeypatch.setattr(PPO, "save", interrupted_save)
    monkeypatch.chdir(tmp_path)
    code = main(["train", "--env", "matrix-climbing", "-n", "256", "--eval-freq", "64"])
    assert code == 130
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handlers are restored
    run = tmp_path / "logs" / "ppo" / "matrix-climbing_1"
    check_run_folder(run)
    # one signal: the save completes; two: the model file is not written, nothing is half-written
    assert (run / "matrix-climbing.zip").is_file() == (signals == 1)
    assert (run / "best_model.zip").is_file()


def test_sigterm_stops_like_ctrl_c(tmp_path):
    (tmp_path / "ppo.yml").write_text(
        yaml.safe_dump({"matrix-climbing": {"n_envs": 4, "n_steps": 32, "batch_size": 64, "callbacks": [
            {"tests.interrupting.SignalAtStep": {"timestep": 256, "signum": int(signal.SIGTERM)}}]}})
    )  # fmt: skip
    result = run_cli(tmp_path, "train", "--env", "matrix-climbing", "-conf", "ppo.yml", "-n", "100000")
    assert result.returncode == 130 and "SIGTERM" in result.stderr
    check_run_folder(tmp_path / "logs" / "ppo" / "matrix-climbing_1")
