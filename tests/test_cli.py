"""The command line through subprocesses, as users run it (tiny budgets)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml


def run_cli(*args, cwd):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "seqmarl", *args], capture_output=True, text=True, cwd=cwd, env=env)


def last_json(stdout):
    """The JSON object a command printed last."""
    return json.loads(stdout[stdout.index("{") : stdout.rindex("}") + 1])


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One short T-PPO run on the climbing game, shared by the enjoy / distill / plot tests."""
    cwd = tmp_path_factory.mktemp("cli")
    result = run_cli(
        "train",
        "--algo",
        "ppo",
        "--env",
        "matrix-climbing",
        "-n",
        "1024",
        "--eval-freq",
        "128",
        "--save-freq",
        "512",
        "-f",
        "logs",
        cwd=cwd,
    )
    assert result.returncode == 0, result.stderr
    return cwd, result


def test_train_writes_the_zoo_log_layout(trained):
    cwd, result = trained
    run_dir = cwd / "logs" / "ppo" / "matrix-climbing_1"
    names = {p.name for p in run_dir.iterdir()}
    expected = {"matrix-climbing.zip", "best_model.zip", "evaluations.npz", "config.yml", "args.yml"}
    assert expected | {"command.txt", "summary.json", "progress.csv"} <= names
    assert any(n.startswith("events.out.tfevents") for n in names)  # tensorboard
    assert any(n.startswith("rl_model_") for n in names)  # --save-freq checkpoints
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary == last_json(result.stdout)
    assert summary["sub_steps"] == 1024 and summary["real_steps"] == 512
    assert summary["matrix_optimum"] == 11.0
    # the speed without the evaluations, and their share of the wall time
    assert summary["eval_mode"] == "greedy"
    assert summary["train_wall_s"] + summary["eval_wall_s"] == pytest.approx(summary["wall_time_s"], abs=0.02)
    assert summary["eval_share"] == pytest.approx(summary["eval_wall_s"] / summary["wall_time_s"], abs=0.01)
    # train_wall_s is rounded to 0.01 s (a short run's ~0.4 s by up to 1 %): the rates agree with it up to that rounding
    rel = 0.006 / summary["train_wall_s"] + 0.001
    assert summary["real_steps_per_s"] == pytest.approx(512 / summary["train_wall_s"], rel=rel)
    assert summary["sub_steps_per_s"] == pytest.approx(1024 / summary["train_wall_s"], rel=rel)
    evaluations = np.load(run_dir / "evaluations.npz")
    # every 128 real steps from the first update (after a rollout of 32 x 16 sub-steps: 256 real
    # steps; none of the untrained model), plus the final model
    assert list(evaluations["real_steps"]) == [256, 384, 512]
    assert evaluations["results"].shape == (len(evaluations["timesteps"]), 10)
    assert evaluations["matrix_scores"][-1] == summary["matrix_score"]
    args = yaml.safe_load((run_dir / "args.yml").read_text())
    assert args["env"] == "matrix-climbing" and args["n_timesteps"] == 1024
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    assert config["rollout_buffer_kwargs"] == {"tau": 0.97}  # the shipped matrix-climbing entry


def test_a_second_run_gets_the_next_number(tmp_path):
    for _ in range(2):
        result = run_cli(
            "train",
            "--algo",
            "dqn",
            "--env",
            "matrix-table1",
            "-n",
            "40",
            "--eval-freq",
            "0",
            "--eval-episodes",
            "1",
            "-params",
            "learning_starts:10",
            cwd=tmp_path,
        )
        assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in (tmp_path / "logs" / "dqn").iterdir()) == ["matrix-table1_1", "matrix-table1_2"]


def test_enjoy_evaluates_the_saved_run_like_training_did(trained):
    cwd, result = trained
    trained_summary = last_json(result.stdout)
    enjoyed = run_cli("enjoy", "--algo", "ppo", "--env", "matrix-climbing", "--n-episodes", "10", cwd=cwd)
    assert enjoyed.returncode == 0, enjoyed.stderr
    summary = last_json(enjoyed.stdout)
    assert summary["matrix_score"] == trained_summary["matrix_score"]
    assert summary["team_return_mean"] == pytest.approx(trained_summary["team_return_mean"])
    best = run_cli("enjoy", "--algo", "ppo", "--env", "matrix-climbing", "--load-best", cwd=cwd)
    assert best.returncode == 0 and last_json(best.stdout)["model"] == "best"
    assert last_json(best.stdout)["matrix_score"] == trained_summary["best_eval_score"]


def test_distill_saves_a_decentralized_policy(trained):
    cwd, _ = trained
    result = run_cli(
        "distill", "--algo", "ppo", "--env", "matrix-climbing", "--n-samples", "600", "--eval-episodes", "10", cwd=cwd
    )
    assert result.returncode == 0, result.stderr
    summary = last_json(result.stdout)
    run_dir = cwd / "logs" / "ppo" / "matrix-climbing_1"
    assert (run_dir / "decentralized.pt").is_file()
    assert json.loads((run_dir / "distill.json").read_text()) == summary
    # a one-step matrix game: greedy behaviour cloning reproduces the greedy joint action
    assert summary["agreement"] == 1.0
    assert summary["decentralized_return_mean"] == pytest.approx(summary["sequential_return_mean"])


def test_plot_draws_learning_curves_and_the_joint_policy(trained):
    cwd, _ = trained
    result = run_cli(
        "plot", "-f", "logs", "--algo", "ppo", "--env", "matrix-climbing", "--matrix", "-y", "matrix_scores", cwd=cwd
    )
    assert result.returncode == 0, result.stderr
    curves = cwd / "logs" / "learning_curves.png"
    heatmap = cwd / "logs" / "ppo" / "matrix-climbing_1" / "joint_policy.png"
    for path in (curves, heatmap):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("storage", [None, "study.log"])
def test_optimize_with_two_trials_writes_a_config_that_train_accepts(tmp_path, storage):
    args = [
        "train",
        "--algo",
        "ppo",
        "--env",
        "matrix-climbing",
        "-optimize",
        "--n-trials",
        "2",
        "-n",
        "512",
        "--n-evaluations",
        "2",
        "--eval-episodes",
        "2",
        "--sampler",
        "random",
        "--study-name",
        "s",
    ]
    if storage:
        args += ["--storage", str(tmp_path / storage)]
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    study_dir = tmp_path / "logs" / "ppo" / "matrix-climbing_optuna" / "s"
    assert (study_dir / "study.db").is_file() == (storage is None)
    rows = (study_dir / "trials.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("number,state,value")
    assert (study_dir / "optimization_history.png").is_file()
    best = yaml.safe_load((study_dir / "best_hyperparams.yml").read_text())
    assert list(best) == ["matrix-climbing"] and best["matrix-climbing"]["n_timesteps"] == 512

    best_file = str(study_dir / "best_hyperparams.yml")
    again = run_cli(
        "train",
        "--algo",
        "ppo",
        "--env",
        "matrix-climbing",
        "-conf",
        best_file,
        "--eval-freq",
        "0",
        "--eval-episodes",
        "1",
        cwd=tmp_path,
    )
    assert again.returncode == 0, again.stderr
    assert last_json(again.stdout)["sub_steps"] >= 512

    # The same command joins the study: the trial count adds up, --max-total-trials caps it.
    joined = run_cli(*args, "--max-total-trials", "3", cwd=tmp_path)
    assert joined.returncode == 0, joined.stderr
    assert len((study_dir / "trials.csv").read_text().splitlines()) == 1 + 3


@pytest.mark.parametrize(
    "args, match",
    [
        (["--algo", "ppo2"], "invalid choice: 'ppo2'"),
        (["--env", "matrix-tabel1"], "Unknown environment id"),
        (["--env", "nosuchmodule:factory"], "Cannot import"),
        (["-params", "learning_rate"], "key:value"),
        (["-params", "learning_rate:[1"], "cannot parse the value"),
        (["-params", "not_a_param:1"], "does not accept ['not_a_param']"),
        (["--env-kwargs", "episode_lenght:3"], "Cannot build env"),
        (["-conf", "missing.yml"], "No hyperparameter file"),
        (["-optimize", "--storage", "postgresql://seqmarl@127.0.0.1:9/none"], "Cannot open the optuna storage"),
        (["-optimize", "--storage", "study.txt"], "neither a journal file"),
    ],
)
def test_bad_input_is_one_line_with_exit_code_2(tmp_path, args, match):
    result = run_cli("train", "--env", "matrix-table1", "-n", "10", *args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert match in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "logs" / "ppo").exists() or not any((tmp_path / "logs" / "ppo").iterdir())


def test_enjoy_without_a_run_names_the_fix(tmp_path):
    result = run_cli("enjoy", "--algo", "dqn", "--env", "matrix-table1", cwd=tmp_path)
    assert result.returncode == 2
    assert "train one first" in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_parallel_wrappers_and_distill_settings_come_from_the_yaml(tmp_path):
    import yaml

    (tmp_path / "ppo.yml").write_text(
        yaml.safe_dump(
            {
                "matrix-climbing": {
                    "n_envs": 4,
                    "n_steps": 16,
                    "batch_size": 32,
                    "n_timesteps": 256,
                    "parallel_wrappers": [{"supersuit.clip_reward_v0": {"lower_bound": -1, "upper_bound": 1}}],
                    "distill": {"n_samples": 300, "epochs": 2, "n_envs": 4},
                }
            }
        )
    )
    trained = run_cli("train", "--env", "matrix-climbing", "-conf", "ppo.yml", cwd=tmp_path)
    assert trained.returncode == 0, trained.stderr
    summary = last_json(trained.stdout)
    assert -1.0 <= summary["team_return_mean"] <= 1.0  # climbing pays up to 11: clipped to [-1, 1] by the wrapper
    distilled = run_cli("distill", "--env", "matrix-climbing", "--eval-episodes", "3", cwd=tmp_path)
    assert distilled.returncode == 0, distilled.stderr
    assert last_json(distilled.stdout)["samples"] >= 300  # the entry's n_samples, not the default 20000


def test_errors_name_the_file_and_a_fallback_to_default_says_so(tmp_path):
    (tmp_path / "mine.yml").write_text("matrix-climbing:\n  nsteps: 8\n")
    refused = run_cli("train", "--env", "matrix-climbing", "-conf", "mine.yml", cwd=tmp_path)
    assert refused.returncode == 2 and "mine.yml" in refused.stderr and "nsteps" in refused.stderr
    fallback = run_cli(
        "train", "--env", "matrix-table1", "-n", "64", "--eval-freq", "0", "--eval-episodes", "1", cwd=tmp_path
    )
    assert fallback.returncode == 0
    assert "has no entry for 'matrix-table1': training with its `default` entry" in fallback.stderr


def test_the_console_script_sees_modules_in_the_current_folder(tmp_path):

    (tmp_path / "my_envs.py").write_text(
        "from seqmarl.envs import make\n\ndef climbing():\n    return make('matrix-climbing')\n"
    )
    (tmp_path / "registers.py").write_text(
        "from seqmarl.envs import make, register\nregister('my-game', lambda: make('matrix-table1'))\n"
    )
    script = str(Path(sys.executable).parent / "seqmarl")  # the console script of this environment
    common = ["-n", "64", "--eval-freq", "0", "--eval-episodes", "1"]
    by_path = subprocess.run(
        [script, "train", "--env", "my_envs:climbing", *common],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert by_path.returncode == 0, by_path.stderr
    registered = subprocess.run(
        [script, "train", "--env", "my-game", "--gym-packages", "registers", *common],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert registered.returncode == 0, registered.stderr


def test_a_team_trains_against_a_scripted_partner_from_the_yaml(tmp_path):
    partner = "def plays_zero(observations, infos):\n    return {a: 0 for a in observations}\n"
    (tmp_path / "partner.py").write_text(partner)
    entry = {"n_timesteps": 256, "n_steps": 64, "batch_size": 64}
    entry.update(learners=["player_0"], others="partner:plays_zero")
    (tmp_path / "ppo.yml").write_text(yaml.safe_dump({"matrix-climbing": entry}))
    trained = run_cli("train", "--env", "matrix-climbing", "-conf", "ppo.yml", "--eval-freq", "128", cwd=tmp_path)
    assert trained.returncode == 0, trained.stderr
    summary = last_json(trained.stdout)
    assert summary["real_steps"] == 256  # one learner: a round is one sub-step
    assert summary["matrix_score"] in (11.0, -30.0, 0.0)  # the payoffs of player_1's action 0
    enjoyed = run_cli("enjoy", "--env", "matrix-climbing", cwd=tmp_path)
    assert enjoyed.returncode == 0 and last_json(enjoyed.stdout)["matrix_score"] == summary["matrix_score"]
    drawn = run_cli("plot", "--algo", "ppo", "--env", "matrix-climbing", "--matrix", cwd=tmp_path)
    assert drawn.returncode == 0, drawn.stderr


@pytest.mark.slow
def test_eval_stochastic_reaches_the_evaluation_and_the_search(tmp_path, monkeypatch):
    from seqmarl.cli import main
    from seqmarl.zoo import optimize as search

    monkeypatch.chdir(tmp_path)
    seen = {}

    class Told(Exception):
        pass

    def capture(experiment, run=None, flags=None, **kwargs):
        seen.update({"deterministic": flags.eval_deterministic, **(kwargs.get("eval_callback_kwargs") or {})})
        raise Told  # nothing to train: only what the evaluation was told

    monkeypatch.setattr("seqmarl.cli.commands.run_training", capture)
    with pytest.raises(Told):
        main(["train", "--algo", "ppo", "--env", "matrix-climbing", "--eval-stochastic"])
    assert seen["deterministic"] is False
    monkeypatch.setattr(search, "run_training", capture)
    seen.clear()
    with pytest.raises(Told):
        main(
            ["train", "--algo", "ppo", "--env", "matrix-climbing", "-optimize", "--n-trials", "1", "--eval-stochastic"]
        )
    assert seen["deterministic"] is False and "trial" in seen
    # no flag: the entry's eval_stochastic scores the trials too; --eval-greedy overrides it
    conf = tmp_path / "ppo.yml"
    conf.write_text("matrix-climbing:\n  eval_stochastic: true\n")
    search_args = ["train", "--env", "matrix-climbing", "-conf", str(conf), "-optimize", "--n-trials", "1"]
    for extra, deterministic in (([], False), (["--eval-greedy"], True)):
        seen.clear()
        with pytest.raises(Told):
            main([*search_args, *extra, "--study-name", f"s{len(extra)}"])
        assert seen["deterministic"] is deterministic


def test_an_entrys_eval_stochastic_is_the_default_of_train_and_enjoy_and_flags_override_it(tmp_path, monkeypatch):
    import contextlib
    import io

    from seqmarl.cli import main

    monkeypatch.chdir(tmp_path)
    conf = tmp_path / "ppo.yml"
    conf.write_text("matrix-climbing:\n  n_envs: 2\n  n_steps: 8\n  batch_size: 16\n  eval_stochastic: true\n")

    def summary(*argv):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main(list(argv)) == 0
        return last_json(out.getvalue())

    base = ["--algo", "ppo", "--env", "matrix-climbing"]
    train = ["train", *base, "-conf", str(conf), "-n", "16", "--eval-freq", "0", "--eval-episodes", "2"]
    assert summary(*train)["eval_mode"] == "stochastic"
    # enjoy reads the entry the run saved (config.yml)
    assert summary("enjoy", *base, "--n-episodes", "2")["eval_mode"] == "stochastic"
    assert summary("enjoy", *base, "--n-episodes", "2", "--greedy")["eval_mode"] == "greedy"
    assert summary(*train, "--eval-greedy")["eval_mode"] == "greedy"
    assert summary("enjoy", *base, "--n-episodes", "2")["eval_mode"] == "stochastic"  # its entry still says so
    assert summary("enjoy", *base, "--n-episodes", "2", "--stochastic")["eval_mode"] == "stochastic"
    with pytest.raises(SystemExit) as refused:
        main([*train, "--eval-greedy", "--eval-stochastic"])
    assert refused.value.code == 2
