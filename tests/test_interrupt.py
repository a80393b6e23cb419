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
from seqmarl.zoo.interrupt import Interruption

ROOT = Path(__file__).resolve().parents[1]


def run_cli(cwd: Path, *args: str, sigint: signal.Handlers = signal.SIG_DFL) -> subprocess.CompletedProcess:
    """``seqmarl *args`` in a new process, started with SIGINT at ``sigint``.

    By default SIGINT starts at its default, as in a terminal where Ctrl-C is pressed, whatever
    this test process started with (a background job of a script starts with SIGINT ignored,
    and a child inherits that).
    """
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "seqmarl", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=lambda: signal.signal(signal.SIGINT, sigint),
    )


@pytest.fixture
def sigint_handler():
    """Sets SIGINT's handler for one test (``set(handler)``) and puts back the one found afterwards."""
    found = signal.getsignal(signal.SIGINT)

    def set_handler(handler):
        signal.signal(signal.SIGINT, handler)

    yield set_handler
    if found is not None:
        signal.signal(signal.SIGINT, found)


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
        yaml.safe_dump(
            {
                "matrix-climbing": {
                    "n_envs": 4,
                    "n_steps": 32,
                    "batch_size": 64,
                    "callbacks": [{"tests.helpers.SignalAtStep": {"timestep": 512, "signals": signals}}],
                }
            }
        )
    )
    result = run_cli(
        tmp_path,
        "train",
        "--env",
        "matrix-climbing",
        "-conf",
        "ppo.yml",
        "-n",
        "100000",
        "--eval-freq",
        "100",
        "--save-freq",
        "256",
    )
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
    result = run_cli(
        tmp_path,
        "train",
        "--env",
        "tests.helpers:InterruptingToy",
        "--env-kwargs",
        "trigger:101",
        f"signals:{signals}",
        "--seed",
        "100",
        "-n",
        "100000",
        "--eval-freq",
        "200",
        "--eval-episodes",
        "3",
    )
    assert result.returncode == 130, result.stderr
    run = next((tmp_path / "logs" / "ppo").iterdir())
    check_run_folder(run)
    with np.load(run / "evaluations.npz") as saved:
        assert len(saved["timesteps"]) >= 1  # the evaluations before the interrupted one
    enjoy_works_or_refuses_in_one_line(tmp_path, "tests.helpers:InterruptingToy")


@pytest.mark.parametrize("signals", [1, 2])
def test_a_signal_during_the_final_save(tmp_path, monkeypatch, sigint_handler, signals):
    """In this process: the model's own save sends the signals, i.e. they arrive mid-write."""
    from stable_baselines3 import PPO

    from tests.helpers import send

    original = PPO.save

    def interrupted_save(self, path, *args, **kwargs):
        if "matrix-climbing" in Path(path).name:  # the final model, not the best one
            send(signals)
        return original(self, path, *args, **kwargs)

    monkeypatch.setattr(PPO, "save", interrupted_save)
    monkeypatch.chdir(tmp_path)
    sigint_handler(signal.default_int_handler)  # as in a terminal, also when pytest runs as a background job
    sigterm = signal.getsignal(signal.SIGTERM)
    code = main(["train", "--env", "matrix-climbing", "-n", "256", "--eval-freq", "64"])
    assert code == 130
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handlers are restored
    assert signal.getsignal(signal.SIGTERM) == sigterm
    run = tmp_path / "logs" / "ppo" / "matrix-climbing_1"
    check_run_folder(run)
    # one signal: the save completes; two: the model file is not written, nothing is half-written
    assert (run / "matrix-climbing.zip").is_file() == (signals == 1)
    assert (run / "best_model.zip").is_file()


def test_sigterm_stops_like_ctrl_c(tmp_path):
    (tmp_path / "ppo.yml").write_text(
        yaml.safe_dump(
            {
                "matrix-climbing": {
                    "n_envs": 4,
                    "n_steps": 32,
                    "batch_size": 64,
                    "callbacks": [{"tests.helpers.SignalAtStep": {"timestep": 256, "signum": int(signal.SIGTERM)}}],
                }
            }
        )
    )
    result = run_cli(tmp_path, "train", "--env", "matrix-climbing", "-conf", "ppo.yml", "-n", "100000")
    assert result.returncode == 130 and "SIGTERM" in result.stderr
    check_run_folder(tmp_path / "logs" / "ppo" / "matrix-climbing_1")


def test_a_process_started_with_sigint_ignored_keeps_ignoring_it(tmp_path):
    """A `nohup ... &` job, or a background job of a script: SIGINT neither stops nor kills training."""
    (tmp_path / "ppo.yml").write_text(
        yaml.safe_dump(
            {
                "matrix-climbing": {
                    "n_envs": 4,
                    "n_steps": 32,
                    "batch_size": 64,
                    "callbacks": [{"tests.helpers.SignalAtStep": {"timestep": 256, "signals": 2}}],
                }
            }
        )
    )
    result = run_cli(
        tmp_path, "train", "--env", "matrix-climbing", "-conf", "ppo.yml", "-n", "1024", sigint=signal.SIG_IGN
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "logs" / "ppo" / "matrix-climbing_1" / "summary.json").read_text())
    assert not summary["interrupted"] and summary["sub_steps"] >= 1024


def own_handler(signum, frame):  # a handler of the program that trains: it must get it back
    raise AssertionError("not expected to be called")


@pytest.mark.parametrize(
    "found", [signal.SIG_IGN, signal.default_int_handler, own_handler], ids=["ignored", "default", "own-handler"]
)
def test_the_handlers_found_are_kept_or_restored(sigint_handler, found):
    from tests.helpers import send

    sigint_handler(found)
    sigterm = signal.signal(signal.SIGTERM, own_handler)
    try:
        with Interruption() as interruption:
            assert signal.getsignal(signal.SIGTERM) not in (own_handler, signal.SIG_DFL)  # SIGTERM stops training
            if found is signal.SIG_IGN:  # ignored when training starts: stays ignored, Ctrl-C does not count
                assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
                send(2)
                assert not interruption.requested
            else:
                send(1)
                assert interruption.requested and interruption.signal == signal.SIGINT
        assert signal.getsignal(signal.SIGINT) is found
        assert signal.getsignal(signal.SIGTERM) is own_handler
    finally:
        signal.signal(signal.SIGTERM, sigterm)
