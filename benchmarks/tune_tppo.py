"""Optuna search for T-PPO settings that solve the paper's multi-task matrix game (issue 3).

Every trial trains unmodified SB3 PPO on ``SequentialEnv`` for a fixed budget of real env steps
on several seeds and is scored exactly (sum over the 10 matrices of the greedy joint policy's
payoff; 100 is optimal). The objective is the mean final score minus a small penalty for the
real steps it took to first reach 100, so that among solvers the faster one wins.

    OMP_NUM_THREADS=1 python benchmarks/tune_tppo.py --n-trials 40 --seeds 2 \\
        --storage sqlite:///benchmarks/results/tune_tppo.db

The search is resumable (same ``--storage`` and ``--study-name``), and every trial's settings and
per-seed scores are written to ``--out`` as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import optuna
from stable_baselines3 import PPO

from seqmarl import make_sequential_vec_env
from seqmarl.envs import make
from seqmarl.zoo.callbacks import EntropyScheduleCallback, MatrixScoreCallback


def sample_settings(trial: optuna.Trial) -> dict[str, Any]:
    """The search space: PPO's own settings, the entropy schedule, the network and the acting order."""
    n_envs = trial.suggest_categorical("n_envs", [8, 16, 32, 64])
    n_steps = trial.suggest_categorical("n_steps", [4, 8, 16, 32])
    return {
        "n_envs": n_envs,
        "n_steps": n_steps,
        "batch_size": min(trial.suggest_categorical("batch_size", [32, 64, 128, 256]), n_envs * n_steps),
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 5e-3, log=True),
        "n_epochs": trial.suggest_categorical("n_epochs", [4, 10, 20]),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3, 0.5]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.0, 0.5, 0.9, 0.95, 1.0]),
        "vf_coef": trial.suggest_categorical("vf_coef", [0.25, 0.5, 1.0]),
        "ent_start": trial.suggest_categorical("ent_start", [0.0, 0.01, 0.05, 0.1, 0.2]),
        "ent_end_fraction": trial.suggest_categorical("ent_end_fraction", [0.25, 0.5, 0.75]),
        "net_width": trial.suggest_categorical("net_width", [64, 128, 256]),
        "order": trial.suggest_categorical("order", ["fixed", "random"]),
    }


def train_and_score(settings: dict[str, Any], seed: int, real_steps: int, game_id: str) -> dict[str, Any]:
    game = make(game_id)
    n_agents = len(game.possible_agents)
    options = {"order": settings["order"]}
    vec_env = make_sequential_vec_env(lambda: make(game_id), n_envs=settings["n_envs"], seed=seed, options=options)
    width = settings["net_width"]
    model = PPO(
        "MlpPolicy",
        vec_env,
        n_steps=settings["n_steps"],
        batch_size=settings["batch_size"],
        learning_rate=settings["learning_rate"],
        n_epochs=settings["n_epochs"],
        clip_range=settings["clip_range"],
        gae_lambda=settings["gae_lambda"],
        vf_coef=settings["vf_coef"],
        ent_coef=settings["ent_start"],
        gamma=1.0,
        policy_kwargs={"net_arch": [width, width]},
        seed=seed,
        device="cpu",
    )
    scorer = MatrixScoreCallback(game, eval_freq=500, options=options)
    callbacks = [scorer]
    if settings["ent_start"] > 0:
        callbacks.append(EntropyScheduleCallback(settings["ent_start"], 0.0, settings["ent_end_fraction"]))
    cpu = time.process_time()
    model.learn(real_steps * n_agents, callback=callbacks)
    return {
        "seed": seed,
        "final_score": scorer.history[-1][1],
        "first_optimal_step": scorer.first_optimal_step,
        "cpu_s": round(time.process_time() - cpu, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--game", default="matrix-multitask")
    parser.add_argument("--n-trials", type=int, default=40)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--real-steps", type=int, default=10_000)
    parser.add_argument("--study-name", default="tppo-multitask")
    parser.add_argument("--storage", default=None, help="optuna storage URL (default: in memory)")
    parser.add_argument("--sampler-seed", type=int, default=0)
    parser.add_argument("--out", default="benchmarks/results/tune_tppo.json")
    args = parser.parse_args(argv)

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    records: list[dict[str, Any]] = json.loads(out.read_text())["trials"] if out.exists() else []

    def objective(trial: optuna.Trial) -> float:
        settings = sample_settings(trial)
        runs = [train_and_score(settings, seed, args.real_steps, args.game) for seed in range(args.seeds)]
        scores = [r["final_score"] for r in runs]
        firsts = [r["first_optimal_step"] if r["first_optimal_step"] is not None else args.real_steps for r in runs]
        value = sum(scores) / len(scores) - 0.1 * (sum(firsts) / len(firsts)) / args.real_steps
        records.append({"trial": trial.number, "settings": settings, "runs": runs, "objective": value})
        out.write_text(json.dumps({"command": " ".join(sys.argv), "trials": records}, indent=1))
        print(f"trial {trial.number}: scores {scores} first {firsts} objective {value:.2f} {settings}", flush=True)
        return value

    study = optuna.create_study(
        study_name=args.study_name,
        storage=args.storage,
        load_if_exists=True,
        direction="maximize",
        sampler=optuna.samplers.TPESampler(seed=args.sampler_seed),
    )
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study.optimize(objective, n_trials=args.n_trials)
    best = study.best_trial
    print(f"best trial {best.number}: objective {best.value:.2f}\n{json.dumps(best.params, indent=1)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
