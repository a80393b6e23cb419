"""The bad-input catalogue: every mistake a user (or an env) can make gets a clear error, never a
silent wrong result. Each case asserts the exception type and a phrase of its message; the CLI
cases assert exit code 2, one line on stderr and no run folder left behind."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import PPO

from seqmarl import (
    AgentAttentionExtractor,
    DecentralizedPolicy,
    EpisodeOverError,
    JointPolicy,
    SequentialEnv,
    SequentialOptions,
    SequentialVecEnv,
    distill,
    evaluate_joint,
    make_sequential_vec_env,
)
from seqmarl.envs import make
from seqmarl.zoo.hyperparams import load_config, load_entry_or_default
from tests.helpers import ToyEnv


# ---------------------------------------------------------------------- envs that break the contract
class Intruder(ToyEnv):
    """Reports an agent that is not in possible_agents, with a huge reward, from real step 2 on."""

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = super().step(actions)
        if self.t >= 2:
            self.agents = [*self.agents, "intruder"]
            observations["intruder"], rewards["intruder"] = np.zeros(2, np.float32), 1e6
        return observations, rewards, terminations, truncations, infos


class WrongShape(ToyEnv):
    def step(self, actions):
        observations, *rest = super().step(actions)
        observations["a1"] = np.zeros(3, np.float32)
        return (observations, *rest)


class DiscreteOutOfRange(ToyEnv):
    def __init__(self) -> None:
        super().__init__(observation_spaces={a: spaces.Discrete(3) for a in ("a0", "a1", "a2")})

    def step(self, actions):
        observations, *rest = super().step(actions)
        observations["a2"] = 5
        return (observations, *rest)


class ForgetsAnAgent(ToyEnv):
    def reset(self, seed=None, options=None):
        observations, infos = super().reset(seed=seed, options=options)
        del observations["a1"]
        return observations, infos


class OutOfBounds(ToyEnv):
    def step(self, actions):
        observations, *rest = super().step(actions)
        observations["a0"] = np.full(2, 7.0, np.float32)  # the space is Box(-1, 1)
        return (observations, *rest)


class NoPossibleAgents(ToyEnv):
    def __init__(self) -> None:
        super().__init__()
        del self.possible_agents


def play(env: SequentialEnv, sub_steps: int = 9) -> None:
    env.reset(seed=0)
    for _ in range(sub_steps):
        env.step(0)


def play_vec(vec_env, steps: int = 9) -> None:
    vec_env.reset()
    for _ in range(steps):
        vec_env.step(np.zeros(vec_env.num_envs, dtype=np.int64))


def model_of(env):
    return PPO("MlpPolicy", env, n_steps=16, batch_size=16, seed=0, device="cpu")


def saved_policy(tmp_path: Path) -> Path:
    env = SequentialEnv(ToyEnv())
    return JointPolicy(model_of(env), env).save(tmp_path / "policy.zip")


def truncated(path: Path) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def flipped(path: Path, entry: str) -> Path:
    """Flip one byte inside ``entry``'s stored data (the zip's checksum no longer matches)."""
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(entry)
    data = bytearray(path.read_bytes())
    position = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2
    data[position] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


def distilled(tmp_path: Path) -> Path:
    game = make("matrix-table1")
    policy = distill(
        model_of(SequentialEnv(game)),
        lambda: make("matrix-table1"),
        n_samples=64,
        epochs=1,
        n_envs=2,
        progress_bar=False,
    )
    return policy.save(tmp_path / "decentralized.pt")


def write_config(tmp_path: Path, text: str) -> Path:
    (tmp_path / "ppo.yml").write_text(text)
    return tmp_path


# ---------------------------------------------------------------------- the catalogue
CASES = {
    # the wrapper and the env contract
    "gymnasium env": (lambda tmp: SequentialEnv(gym.make("CartPole-v1")), TypeError, "single-agent Gymnasium env"),
    "no possible_agents": (lambda tmp: SequentialEnv(NoPossibleAgents()), TypeError, "has no `possible_agents`"),
    "order returns None": (
        lambda tmp: SequentialEnv(ToyEnv(), order=lambda live, rng: None).reset(seed=0),
        ValueError,
        "returned None, which is not a permutation",
    ),
    "order of mixed types": (
        lambda tmp: SequentialEnv(ToyEnv(), order=lambda live, rng: [1, "a0", "a1"]).reset(seed=0),
        ValueError,
        "not a permutation of the live agents",
    ),
    "unknown order": (lambda tmp: SequentialEnv(ToyEnv(), order="alphabetical"), ValueError, "order must be"),
    "agent outside possible_agents": (
        lambda tmp: play(SequentialEnv(Intruder())),
        ValueError,
        r"agent 'intruder' in its agents at real env step 2 .* not one of possible_agents",
    ),
    "observation of the wrong shape": (
        lambda tmp: play(SequentialEnv(WrongShape())),
        ValueError,
        r"Agent 'a1'.s observation at real env step 1 .*expected shape \(2,\), got shape \(3,\)",
    ),
    "Discrete observation out of range": (
        lambda tmp: play(SequentialEnv(DiscreteOutOfRange())),
        ValueError,
        r"Agent 'a2'.s observation at real env step 1 .*expected an integer in \[0, 3\), got 5",
    ),
    "reset omits a live agent": (
        lambda tmp: SequentialEnv(ForgetsAnAgent()).reset(seed=0),
        ValueError,
        r"no observation for the live agents \['a1'\] at reset\(\)",
    ),
    "out of bounds under the full check": (
        lambda tmp: play(SequentialEnv(OutOfBounds(), check_env_contract="full")),
        ValueError,
        "is outside it",
    ),
    "unknown contract level": (
        lambda tmp: SequentialEnv(ToyEnv(), check_env_contract="strict"),
        ValueError,
        "check_env_contract must be one of",
    ),
    "NaN reward": (
        lambda tmp: play(SequentialEnv(ToyEnv(reward_fn=lambda t, a: dict.fromkeys(a, float("nan"))))),
        ValueError,
        "received a non-finite reward",
    ),
    "action outside the common space": (
        lambda tmp: (env := SequentialEnv(ToyEnv()), env.reset(seed=0), env.step(7)),
        ValueError,
        "outside the sequential env's action space",
    ),
    "step before reset": (lambda tmp: SequentialEnv(ToyEnv()).step(0), EpisodeOverError, "call env.reset"),
    "mixed Discrete and Box agents": (
        lambda tmp: SequentialEnv(
            ToyEnv(action_spaces={"a0": spaces.Discrete(2), "a1": spaces.Box(-1, 1, (2,)), "a2": spaces.Discrete(2)})
        ),
        ValueError,
        "mix action space types",
    ),
    "include_state without state_space": (
        lambda tmp: SequentialEnv(ToyEnv(), include_state=True),
        ValueError,
        "has no `state_space`",
    ),
    "mask that allows nothing": (
        lambda tmp: SequentialEnv(ToyEnv(mask_fn=lambda agent, t: [0, 0, 0])).reset(seed=0),
        ValueError,
        "allows no action at all",
    ),
    "options given twice": (
        lambda tmp: SequentialEnv(ToyEnv(), SequentialOptions(), order="random"),
        ValueError,
        "given twice",
    ),
    # the vec env and its factory
    "n_envs as a string": (
        lambda tmp: make_sequential_vec_env(ToyEnv, n_envs="2"),
        TypeError,
        "n_envs must be an integer",
    ),
    "n_envs as a float": (
        lambda tmp: make_sequential_vec_env(ToyEnv, n_envs=1.5),
        TypeError,
        "n_envs must be an integer",
    ),
    "no env copies": (lambda tmp: make_sequential_vec_env(ToyEnv, n_envs=0), ValueError, "n_envs must be at least 1"),
    "seed as a string": (lambda tmp: make_sequential_vec_env(ToyEnv, seed="0"), TypeError, "seed must be an integer"),
    "an env, not a factory": (lambda tmp: make_sequential_vec_env(ToyEnv(), n_envs=2), TypeError, "factory"),
    "one instance for two copies": (
        lambda tmp: (shared := ToyEnv(), make_sequential_vec_env(lambda: shared, n_envs=2)),
        ValueError,
        "same PettingZoo env instance twice",
    ),
    "env_fns that are no factories": (lambda tmp: SequentialVecEnv([ToyEnv()]), TypeError, "list of factories"),
    "agent outside possible_agents, batched": (
        lambda tmp: play_vec(make_sequential_vec_env(Intruder, n_envs=2)),
        ValueError,
        r"agent 'intruder' in its agents at real env step 2 \(env copy 0\)",
    ),
    # worker processes
    "main_envs without workers": (
        lambda tmp: SequentialVecEnv([ToyEnv] * 2, main_envs=1),
        ValueError,
        "need worker processes",
    ),
    "negative workers": (
        lambda tmp: SequentialVecEnv([ToyEnv] * 2, n_workers=-1),
        ValueError,
        "n_workers must be at least 0",
    ),
    "a contract violation inside a worker": (
        lambda tmp: play_vec(
            make_sequential_vec_env(WrongShape, n_envs=2, vec_env_kwargs={"n_workers": 1, "start_method": "fork"})
        ),
        ValueError,
        r"Agent 'a1'.s observation at real env step 1",
    ),
    # the joint policy
    "not an SB3 model": (lambda tmp: JointPolicy(object(), SequentialEnv(ToyEnv())), TypeError, "Stable-Baselines3"),
    "a model of another env": (
        lambda tmp: JointPolicy(model_of(SequentialEnv(ToyEnv(n_agents=2))), ToyEnv()),
        ValueError,
        "do not match this SequentialEnv",
    ),
    "a plain SB3 zip": (
        lambda tmp: (model_of(SequentialEnv(ToyEnv())).save(tmp / "plain.zip"), JointPolicy.load(tmp / "plain.zip")),
        ValueError,
        "without seqmarl's options",
    ),
    "a truncated policy": (
        lambda tmp: JointPolicy.load(truncated(saved_policy(tmp))),
        ValueError,
        r"policy\.zip is not a readable saved model .*truncated",
    ),
    "a flipped byte in a policy": (
        lambda tmp: JointPolicy.load(flipped(saved_policy(tmp), "policy.pth")),
        ValueError,
        r"policy\.zip is corrupted",
    ),
    "a policy loaded against another env": (
        lambda tmp: JointPolicy.load(saved_policy(tmp), env=ToyEnv(n_agents=4)),
        ValueError,
        "differ from the policy's",
    ),
    "saving a lambda order": (
        lambda tmp: (
            env := SequentialEnv(ToyEnv(), order=lambda live, rng: live),
            JointPolicy(model_of(env), env).save(tmp / "p.zip"),
        ),
        ValueError,
        "cannot be saved",
    ),
    "infos of another length": (
        lambda tmp: (
            env := SequentialEnv(ToyEnv()),
            JointPolicy(model_of(env), env).predict_batch([ToyEnv().reset(seed=0)[0]], infos=[{}, {}]),
        ),
        ValueError,
        "infos has 2 entries for 1 observation dicts",
    ),
    "the state is missing": (
        lambda tmp: (
            env := SequentialEnv(ToyEnv(with_state=True), include_state=True),
            JointPolicy(model_of(env), env).predict(ToyEnv().reset(seed=0)[0]),
        ),
        ValueError,
        r"pass state=env\.state\(\)",
    ),
    "no evaluation episodes": (
        lambda tmp: (env := SequentialEnv(ToyEnv()), evaluate_joint(model_of(env), ToyEnv(), n_eval_episodes=0)),
        ValueError,
        "n_eval_episodes must be at least 1",
    ),
    # the extractor
    "an extractor without layout": (
        lambda tmp: PPO(
            "MlpPolicy", SequentialEnv(ToyEnv()), policy_kwargs={"features_extractor_class": AgentAttentionExtractor}
        ),
        TypeError,
        "needs the env's encoder",
    ),
    "attention without previous actions": (
        lambda tmp: (
            AgentAttentionExtractor.policy_kwargs(SequentialEnv(ToyEnv(), share_actions=False))
            and PPO(
                "MlpPolicy",
                SequentialEnv(ToyEnv(), share_actions=False),
                policy_kwargs=AgentAttentionExtractor.policy_kwargs(SequentialEnv(ToyEnv(), share_actions=False)),
            )
        ),
        ValueError,
        "share_actions=False",
    ),
    "an extractor with no room for own features": (
        lambda tmp: PPO(
            "MlpPolicy",
            SequentialEnv(ToyEnv()),
            policy_kwargs=AgentAttentionExtractor.policy_kwargs(SequentialEnv(ToyEnv()), features_dim=12),
        ),
        ValueError,
        "leaves no room",
    ),
    # the distiller
    "distill from an env, not a factory": (
        lambda tmp: distill(model_of(SequentialEnv(make("matrix-table1"))), make("matrix-table1")),
        TypeError,
        "factory",
    ),
    "no samples to distill": (
        lambda tmp: distill(model_of(SequentialEnv(make("matrix-table1"))), lambda: make("matrix-table1"), n_samples=0),
        ValueError,
        "n_samples must be a positive integer",
    ),
    "an unknown rollout": (
        lambda tmp: distill(
            model_of(SequentialEnv(make("matrix-table1"))), lambda: make("matrix-table1"), rollout="random"
        ),
        ValueError,
        "rollout must be",
    ),
    "a truncated decentralized policy": (
        lambda tmp: DecentralizedPolicy.load(truncated(distilled(tmp))),
        ValueError,
        r"decentralized\.pt is not a file written by DecentralizedPolicy\.save\(\): it is truncated",
    ),
    "a flipped byte in a decentralized policy": (
        lambda tmp: DecentralizedPolicy.load(flipped(distilled(tmp), "weights.pt")),
        ValueError,
        r"decentralized\.pt is corrupted",
    ),
    # the config loader
    "an unknown YAML key": (
        lambda tmp: load_config("ppo", "x", config_dir=write_config(tmp, "x:\n  nsteps: 8\n")),
        ValueError,
        r"PPO does not accept \['nsteps'\]",
    ),
    "invalid YAML": (
        lambda tmp: load_config("ppo", "x", config_dir=write_config(tmp, "x: [1, 2\n")),
        ValueError,
        "is not valid YAML",
    ),
    "an unknown algorithm": (lambda tmp: load_config("ppo2", "x"), ValueError, "Unknown algorithm 'ppo2'"),
    "a bad schedule": (
        lambda tmp: load_config("ppo", "x", config_dir=write_config(tmp, "x:\n  learning_rate: lin_fast\n")),
        ValueError,
        "Bad schedule",
    ),
    "gamma twice": (
        lambda tmp: load_config(
            "ppo", "x", n_agents=2, config_dir=write_config(tmp, "x:\n  gamma: 0.9\n  marl_gamma: 0.9\n")
        ),
        ValueError,
        "either `marl_gamma`",
    ),
    "an unknown option value in YAML": (
        lambda tmp: load_config("ppo", "x", config_dir=write_config(tmp, "x:\n  order: alphabetical\n")),
        ValueError,
        "order must be",
    ),
    "a YAML key typo": (
        lambda tmp: load_config("ppo", "x", config_dir=write_config(tmp, "x:\n  nsteps: 8\n")),
        ValueError,
        r"\(entry 'x' of .*ppo\.yml\)\. Did you mean 'n_steps' for 'nsteps'\?",
    ),
    "an override typo is not blamed on the file": (
        lambda tmp: load_config(
            "ppo", "x", overrides={"nsteps": 8}, config_dir=write_config(tmp, "x:\n  n_steps: 8\n")
        ),
        ValueError,
        r"PPO does not accept \['nsteps'\] \(given as overrides \(-params\)\)\. Did you mean 'n_steps'",
    ),
    "an id without its version": (
        lambda tmp: load_entry_or_default("ppo", "lbf/Foraging-8x8-2p-3f"),
        ValueError,
        r"an id without its version; pass --env lbf/Foraging-8x8-2p-3f-v3",
    ),
    "observations of another agent count": (
        lambda tmp: JointPolicy(model_of(SequentialEnv(ToyEnv())), ToyEnv()).predict(ToyEnv(n_agents=4).reset()[0]),
        ValueError,
        r"agents \['a0', 'a1', 'a2', 'a3'\], but this policy acts for \['a0', 'a1', 'a2'\] \(3 agents\)",
    ),
    "observations of another shape": (
        lambda tmp: JointPolicy(model_of(SequentialEnv(ToyEnv())), ToyEnv()).predict(
            {a: np.zeros(5, np.float32) for a in ("a0", "a1", "a2")}
        ),
        ValueError,
        r"Agent 'a0'.s observation has shape \(5,\), but this policy was trained with \(2,\) "
        r"\(its agents: \['a0', 'a1', 'a2'\]\)",
    ),
    "an import path that is no env factory": (
        lambda tmp: make("tests.helpers:nothing_here"),
        ValueError,
        "nothing_here",
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_is_refused_clearly(name, tmp_path):
    build, error, phrase = CASES[name]
    with pytest.raises(error, match=phrase):
        build(tmp_path)


def test_the_catalogue_is_broad():
    assert len(CASES) >= 30


# ---------------------------------------------------------------------- the command line
ROOT = Path(__file__).resolve().parents[1]


def cli(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    # the repository on the path: `--env tests.helpers:ToyEnv` imports from it
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    return subprocess.run(
        [sys.executable, "-m", "seqmarl", *args], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env
    )


CLI_CASES = {
    "no evaluation episodes": (
        ["train", "--env", "matrix-climbing", "-n", "64", "--eval-episodes", "0"],
        "--eval-episodes must be at least 1",
    ),
    "invalid YAML": (["train", "--env", "matrix-climbing", "-conf", "bad.yml"], "bad.yml is not valid YAML"),
    "an unknown env id": (["train", "--env", "matrix-clmbing"], "matrix-climbing"),
    "a parameter without a value": (["train", "--env", "matrix-climbing", "-params", "n_steps"], "key:value"),
    "a missing model to continue": (["train", "--env", "matrix-climbing", "-i", "nope.zip"], "no such file"),
    "negative workers": (["train", "--env", "matrix-climbing", "--n-workers", "-1"], "--n-workers must be at least 0"),
    "nothing to enjoy": (["enjoy", "--env", "matrix-climbing"], "No runs of ppo"),
    "no timesteps": (
        ["train", "--env", "matrix-climbing", "-n", "0"],
        "-n must be a positive number of timesteps, got 0 (omit it for the entry's n_timesteps)",
    ),
    "negative timesteps": (["train", "--env", "matrix-climbing", "-n", "-5"], "-n must be a positive number"),
    "negative timesteps of a search": (
        ["train", "--env", "matrix-climbing", "-n", "-5", "-optimize"],
        "-n must be a positive number",
    ),
    "a learner that is no agent": (
        ["train", "--env", "matrix-climbing", "-params", "learners:['red_9']"],
        "learners ['red_9'] are not agents of the env; its possible_agents are ['player_0', 'player_1']",
    ),
    "an id without its version": (
        ["train", "--env", "lbf/Foraging-8x8-2p-3f"],
        "pass --env lbf/Foraging-8x8-2p-3f-v3",
    ),
    "a -params typo": (
        ["train", "--env", "matrix-climbing", "-params", "nsteps:8"],
        "(given as overrides (-params)). Did you mean 'n_steps' for 'nsteps'?",
    ),
    "a turn-based AEC env": (
        ["train", "--env", "tests.test_bad_inputs:turn_based_env"],
        "is a turn-based PettingZoo AEC env",
    ),
}


def turn_based_env():
    """A PettingZoo AEC env whose agents take turns (not parallelizable): PettingZoo's tic-tac-toe."""
    from pettingzoo.classic import tictactoe_v3

    return tictactoe_v3.env()


@pytest.mark.parametrize("name", sorted(CLI_CASES))
def test_the_cli_refuses_in_one_line_with_exit_code_2_and_no_run_folder(name, tmp_path):
    (tmp_path / "bad.yml").write_text("a: [1, 2\nb: }")
    args, phrase = CLI_CASES[name]
    result = cli(tmp_path, *args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and phrase in lines[0], result.stderr
    assert not (tmp_path / "logs").exists()


def test_enjoy_of_a_corrupted_model_says_what_else_to_load(tmp_path):
    assert cli(tmp_path, "train", "--env", "matrix-climbing", "-n", "256", "--eval-freq", "64").returncode == 0
    run = tmp_path / "logs" / "ppo" / "matrix-climbing_1"
    truncated(run / "matrix-climbing.zip")
    result = cli(tmp_path, "enjoy", "--env", "matrix-climbing")
    assert result.returncode == 2
    (line,) = result.stderr.strip().splitlines()
    assert "matrix-climbing.zip is not a readable saved model" in line and "--load-best" in line
    best = cli(tmp_path, "enjoy", "--env", "matrix-climbing", "--load-best")
    assert best.returncode == 0 and json.loads(best.stdout)["model"] == "best"


def test_an_unknown_mamujoco_partition_is_one_line_with_the_closest(tmp_path):
    pytest.importorskip("gymnasium_robotics")
    result = cli(tmp_path, "train", "--env", "mamujoco/HalfCheetah-6x2")
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    # (gymnasium-robotics and MuJoCo print lines of their own when imported; ours is the last)
    line = result.stderr.strip().splitlines()[-1]
    assert "Unknown mamujoco task 'HalfCheetah-6x2'" in line and "'mamujoco/HalfCheetah-6x1'" in line, line
    assert not (tmp_path / "logs").exists()


def test_a_misspelt_vmas_kwarg_is_refused_not_ignored(tmp_path):
    pytest.importorskip("vmas")
    with pytest.raises(TypeError, match=r"\{'n_agent': 4\} passed but not used by the scenario"):
        make("vmas/balance", n_agent=4)
    result = cli(tmp_path, "train", "--env", "vmas/balance", "--env-kwargs", "n_agent:4")
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert "Cannot build env 'vmas/balance' with env_kwargs {'n_agent': 4}" in line and "spelling" in line, line
    assert not (tmp_path / "logs").exists()


def test_the_mpe2_rename_warning_is_one_line_once_per_command_and_reads_the_right_way(tmp_path):
    pytest.importorskip("mpe2")
    from seqmarl.envs.families import _submodules

    installed = [v for v in ("simple_spread_v3", "simple_spread_v4") if v in _submodules("mpe2")]
    if len(installed) != 1:
        pytest.skip("needs an mpe2 with one of simple_spread_v3 / _v4")
    (name,) = installed
    requested = "simple_spread_v3" if name.endswith("v4") else "simple_spread_v4"
    small = ["n_envs:1", "n_steps:32", "batch_size:32"]
    result = cli(
        tmp_path,
        "train",
        "--env",
        f"mpe2/{requested}",
        "-n",
        "32",
        "--eval-freq",
        "0",
        "--eval-episodes",
        "1",
        "-params",
        *small,
    )
    assert result.returncode == 0, result.stderr
    warned = [line for line in result.stderr.splitlines() if "is named" in line]
    newer = "a newer" if name.endswith("v4") else "an older"
    assert warned == [
        f"seqmarl: warning: mpe2/{requested} is named {name} in the installed ({newer}) mpe2: "
        f"building mpe2/{name}. (UserWarning)"
    ], result.stderr


def test_a_model_in_another_env_is_blamed_on_the_env_and_continuing_counts_both_runs(tmp_path):
    small = ["-params", "n_envs:1", "n_steps:32", "batch_size:32", "order:random"]
    quick = ["train", "--env", "tests.helpers:ToyEnv", "-n", "64", "--eval-freq", "0", "--eval-episodes", "1"]
    first = cli(tmp_path, *quick, *small)
    assert first.returncode == 0, first.stderr
    (run,) = (tmp_path / "logs" / "ppo").iterdir()
    (model,) = (p for p in run.glob("*.zip") if p.name != "best_model.zip")
    before = json.loads((run / "summary.json").read_text())

    # enjoy with 4 agents: the env is wrong, not the file (no "--load-best")
    enjoyed = cli(tmp_path, "enjoy", "--env", "tests.helpers:ToyEnv", "--env-kwargs", "n_agents:4")
    assert enjoyed.returncode == 2, enjoyed.stderr
    (line,) = enjoyed.stderr.strip().splitlines()
    assert "differ from the policy's" in line and "config.yml" in line and "--load-best" not in line, line

    # continued in an env of other agents and options: the agents are named, not an option
    other = cli(tmp_path, "train", "--env", "tests.helpers:ToyEnv", "--env-kwargs", "n_agents:2", "-i", str(model))
    assert other.returncode == 2, other.stderr
    line = other.stderr.strip().splitlines()[-1]
    assert "The env's agents ['a0', 'a1'] differ from the policy's ['a0', 'a1', 'a2']" in line, line
    assert "order" not in line, line

    # continued in its own env: this run's sub-steps and real steps, and the totals over both runs
    again = cli(tmp_path, *quick, "-i", str(model), *small)
    assert again.returncode == 0, again.stderr
    (second,) = (p for p in (tmp_path / "logs" / "ppo").iterdir() if p != run)
    summary = json.loads((second / "summary.json").read_text())
    assert summary["sub_steps"] == 64 and summary["sub_steps_total"] == before["sub_steps"] + 64
    assert 0 < summary["real_steps"] <= 64
    assert summary["real_steps_total"] == before["real_steps"] + summary["real_steps"]
