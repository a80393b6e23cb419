"""Benchmark: T-PPO (plain and regularized) and T-DQN, distilled to decentralized policies.

For each task the script trains the sequential model, distills it with ``seqmarl.distill``
(behaviour cloning on greedy rollouts), and reports the sequential vs distilled return, the
action agreement, and distillation time as a fraction of training time (both measured in the
same process, as CPU seconds and wall seconds).

    OMP_NUM_THREADS=1 python benchmarks/distill.py --task matrix --seeds 5 --out benchmarks/results/distill_matrix.json
    OMP_NUM_THREADS=1 python benchmarks/distill.py --task spread spread10 --out benchmarks/results/distill_spread.json

Tasks:

``matrix``    the paper's multi-task matrix game (optimum 100), scored exactly; algorithms
              ``dqn`` (zoo config), ``ppo`` (SB3 PPO + AgentAttentionExtractor), ``ppo-reg``
              (RegularizedPPO, the paper's KL/L1 variant).
``spread``    mpe2 ``simple_spread_v3`` N=3; ``ppo`` and ``ppo-reg``; 100+ evaluation episodes;
              score ``(R_distilled - R_random) / (R_sequential - R_random)``.
``spread10``  ``simple_spread_v3`` N=10, briefly trained: parameter count vs the N=3 model.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # several times faster on small CPUs

import numpy as np
import torch as th
from stable_baselines3 import PPO

from seqmarl import AgentAttentionExtractor, JointPolicy, distill, evaluate_joint, make_sequential_vec_env
from seqmarl.algos import RegularizedPPO
from seqmarl.envs import make
from seqmarl.zoo import load_config

SPREAD = "mpe2/simple_spread_v3"


def n_parameters(model: Any) -> int:
    return sum(p.numel() for p in model.policy.parameters())


def build(algo: str, env_id: str, env_kwargs: dict[str, Any], seed: int, ppo_kwargs: dict[str, Any]) -> Any:
    """Model and its VecEnv; ``dqn`` comes from zoo_configs, the PPOs from ``ppo_kwargs``."""
    n_agents = len(make(env_id, **env_kwargs).possible_agents)
    if algo == "dqn":
        config = load_config("dqn", env_id, n_agents=n_agents)
        vec_env = make_sequential_vec_env(lambda: make(env_id, **env_kwargs), n_envs=config.n_envs, seed=seed)
        return config.algo_class(env=vec_env, seed=seed, device="cpu", **config.model_kwargs), config.n_timesteps
    from seqmarl import transformed_gamma

    kwargs = dict(ppo_kwargs)
    n_envs, steps = kwargs.pop("n_envs"), kwargs.pop("n_timesteps")
    vec_env = make_sequential_vec_env(lambda: make(env_id, **env_kwargs), n_envs=n_envs, seed=seed)
    kwargs.update(gamma=transformed_gamma(0.99, n_agents), seed=seed, device="cpu")
    if algo == "ppo":
        return PPO("MlpPolicy", vec_env, policy_kwargs=AgentAttentionExtractor.policy_kwargs(vec_env), **kwargs), steps
    if algo == "ppo-reg":
        return RegularizedPPO("AttentionPolicy", vec_env, **kwargs), steps
    raise ValueError(f"unknown algo {algo!r}")


def timed(fn: Any) -> tuple[Any, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = fn()
    return result, time.perf_counter() - wall, time.process_time() - cpu


def run_matrix(algo: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    env_id = "matrix-multitask"
    ppo_kwargs = dict(n_envs=8, n_timesteps=args.matrix_steps, n_steps=32, batch_size=64, learning_rate=1e-3)
    if algo == "ppo":
        ppo_kwargs["ent_coef"] = 0.0
    th.manual_seed(seed)
    model, steps = build(algo, env_id, {}, seed, ppo_kwargs)
    _, train_wall, train_cpu = timed(lambda: model.learn(steps))
    game = make(env_id)
    joint = JointPolicy(model, game)
    sequential = float(game.score_deterministic(lambda obs: joint.predict(obs)).sum())
    policy, dist_wall, dist_cpu = timed(
        lambda: distill(model, lambda: make(env_id), n_samples=args.matrix_samples, seed=seed, progress_bar=False)
    )
    distilled = float(game.score_deterministic(lambda obs: policy.predict(obs)).sum())
    same_actions = all(
        policy.predict(game.observation_for(t)) == joint.predict(game.observation_for(t)) for t in range(10)
    )
    return {
        "task": "matrix",
        "algo": algo,
        "seed": seed,
        "train_substeps": steps,
        "parameters": n_parameters(model),
        "sequential": sequential,
        "distilled": distilled,
        "same_greedy_actions": same_actions,
        "agreement": policy.info.agreement,
        "joint_agreement": policy.info.joint_agreement,
        "train_wall_s": train_wall,
        "train_cpu_s": train_cpu,
        "distill_wall_s": dist_wall,
        "distill_cpu_s": dist_cpu,
        "epochs": len(policy.info.curve),
    }


def random_return(n_agents: int, episodes: int, seed: int) -> tuple[float, float]:
    env = make(SPREAD, N=n_agents)
    returns = []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        for agent in env.possible_agents:
            env.action_space(agent).seed(seed + episode + 7919 * env.possible_agents.index(agent))
        total = 0.0
        while env.agents:
            _, rewards, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
            total += float(np.mean(list(rewards.values())))
        returns.append(total)
    return float(np.mean(returns)), float(np.std(returns))


def spread_ppo_kwargs(args: argparse.Namespace, steps: int) -> dict[str, Any]:
    return dict(n_envs=8, n_timesteps=steps, n_steps=150, batch_size=300, n_epochs=5, learning_rate=1e-3, ent_coef=0.01)


def run_spread(algo: str, seed: int, args: argparse.Namespace, baseline: tuple[float, float]) -> list[dict[str, Any]]:
    """Train once, then distill with plain BC and (``--dagger K``) with K DAgger rounds."""
    th.manual_seed(seed)
    model, steps = build(algo, SPREAD, {"N": 3}, seed, spread_ppo_kwargs(args, args.spread_steps))
    _, train_wall, train_cpu = timed(lambda: model.learn(steps))
    eval_seed = 100_000
    sequential = evaluate_joint(model, make(SPREAD, N=3), n_eval_episodes=args.eval_episodes, seed=eval_seed)
    assert isinstance(sequential[0], float)
    records = []
    for dagger in sorted({0, args.dagger}):
        policy, dist_wall, dist_cpu = timed(
            lambda dagger=dagger: distill(
                model,
                lambda: make(SPREAD, N=3),
                n_samples=args.spread_samples,
                batch_size=args.distill_batch_size,
                patience=args.patience,
                dagger_iterations=dagger,
                dagger_samples=args.dagger_samples,
                seed=seed,
                progress_bar=False,
            )
        )
        distilled = policy.evaluate(make(SPREAD, N=3), n_eval_episodes=args.eval_episodes, seed=eval_seed)
        assert isinstance(distilled[0], float)
        r_random = baseline[0]
        records.append(
            {
                "task": "spread",
                "algo": algo,
                "seed": seed,
                "dagger": dagger,
                "train_substeps": steps,
                "parameters": n_parameters(model),
                "random": baseline,
                "sequential": sequential,
                "distilled": distilled,
                "normalized": (distilled[0] - r_random) / (sequential[0] - r_random),
                "agreement": policy.info.agreement,
                "joint_agreement": policy.info.joint_agreement,
                "train_wall_s": train_wall,
                "train_cpu_s": train_cpu,
                "distill_wall_s": dist_wall,
                "distill_cpu_s": dist_cpu,
                "distill_samples": policy.info.n_samples,
                "epochs": len(policy.info.curve),
            }
        )
    return records


def run_spread10(args: argparse.Namespace) -> dict[str, Any]:
    counts = {}
    for n in (3, 10):
        model, _ = build("ppo", SPREAD, {"N": n}, 0, spread_ppo_kwargs(args, 0))
        counts[n] = n_parameters(model)
        mlp = PPO("MlpPolicy", make_sequential_vec_env(lambda n=n: make(SPREAD, N=n), n_envs=1), device="cpu")
        counts[f"mlp_{n}"] = n_parameters(mlp)
    model, steps = build("ppo", SPREAD, {"N": 10}, 0, spread_ppo_kwargs(args, args.spread10_steps))
    _, wall, _ = timed(lambda: model.learn(steps))
    mean, std = evaluate_joint(model, make(SPREAD, N=10), n_eval_episodes=10, seed=100_000)  # type: ignore[misc]
    return {
        "task": "spread10",
        "parameters_n3": counts[3],
        "parameters_n10": counts[10],
        "growth": counts[10] / counts[3] - 1,
        "mlp_parameters_n3": counts["mlp_3"],
        "mlp_parameters_n10": counts["mlp_10"],
        "mlp_growth": counts["mlp_10"] / counts["mlp_3"] - 1,
        "train_substeps": steps,
        "train_wall_s": wall,
        "return_n10": (mean, std),
    }


def print_tables(records: list[dict[str, Any]]) -> None:
    matrix = [r for r in records if r["task"] == "matrix"]
    if matrix:
        print("\nmulti-task matrix game (exact greedy score, optimum 100)")
        print(
            f"{'algo':<8} {'seed':>4} {'sequential':>10} {'distilled':>9} {'same acts':>9} {'agree':>6} "
            f"{'distill/train cpu':>17} {'wall':>6}"
        )
        for r in matrix:
            print(
                f"{r['algo']:<8} {r['seed']:>4} {r['sequential']:>10.1f} {r['distilled']:>9.1f} "
                f"{r['same_greedy_actions']!s:>9} {r['agreement']:>6.3f} "
                f"{r['distill_cpu_s'] / r['train_cpu_s']:>17.3f} {r['distill_wall_s'] / r['train_wall_s']:>6.3f}"
            )
        for algo in sorted({r["algo"] for r in matrix}):
            runs = [r for r in matrix if r["algo"] == algo]
            hits = sum(r["distilled"] == r["sequential"] for r in runs)
            print(f"  {algo}: distilled == sequential on {hits}/{len(runs)} seeds")
    spread = [r for r in records if r["task"] == "spread"]
    if spread:
        print("\nsimple_spread_v3 N=3 (team return, mean +- std over evaluation episodes)")
        print(
            f"{'algo':<8} {'seed':>4} {'dagger':>6} {'substeps':>9} {'random':>14} "
            f"{'sequential':>14} {'distilled':>14} "
            f"{'normalized':>10} {'agree':>6} {'joint agree':>11} {'distill/train cpu':>17} {'wall':>6}"
        )
        for r in spread:
            fmt = lambda x: f"{x[0]:.2f}+-{x[1]:.2f}"  # noqa: E731
            print(
                f"{r['algo']:<8} {r['seed']:>4} {r.get('dagger', 0):>6} {r['train_substeps']:>9} "
                f"{fmt(r['random']):>14} "
                f"{fmt(r['sequential']):>14} {fmt(r['distilled']):>14} {r['normalized']:>10.3f} "
                f"{r['agreement']:>6.3f} {r['joint_agreement']:>11.3f} "
                f"{r['distill_cpu_s'] / r['train_cpu_s']:>17.3f} {r['distill_wall_s'] / r['train_wall_s']:>6.3f}"
            )
    for r in records:
        if r["task"] == "spread10":
            print(
                f"\nsimple_spread_v3 parameters (PPO + AgentAttentionExtractor): N=3 {r['parameters_n3']}, "
                f"N=10 {r['parameters_n10']} (+{100 * r['growth']:.1f}%); plain MlpPolicy: "
                f"{r['mlp_parameters_n3']} -> {r['mlp_parameters_n10']} (+{100 * r['mlp_growth']:.1f}%). "
                f"N=10 trained {r['train_substeps']} sub-steps in {r['train_wall_s']:.0f} s, "
                f"return {r['return_n10'][0]:.1f}+-{r['return_n10'][1]:.1f} (10 episodes)"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--task", nargs="+", default=["matrix", "spread", "spread10"], choices=["matrix", "spread", "spread10"]
    )
    parser.add_argument(
        "--algo", nargs="+", default=None, help="default: dqn ppo ppo-reg (matrix), ppo ppo-reg (spread)"
    )
    parser.add_argument("--seeds", type=int, default=5, help="seeds for the matrix game")
    parser.add_argument("--spread-seeds", type=int, default=1)
    parser.add_argument("--matrix-steps", type=int, default=40_000, help="PPO sub-steps on the matrix game")
    parser.add_argument("--matrix-samples", type=int, default=4_000)
    parser.add_argument("--spread-steps", type=int, default=900_000, help="sub-steps (3 per real step)")
    parser.add_argument("--spread-samples", type=int, default=45_000, help="agent decisions for distillation")
    parser.add_argument("--spread10-steps", type=int, default=30_000)
    parser.add_argument("--dagger", type=int, default=0, help="DAgger iterations on simple_spread")
    parser.add_argument("--dagger-samples", type=int, default=None, help="decisions per DAgger round")
    parser.add_argument("--distill-batch-size", type=int, default=512, help="BC minibatch size on simple_spread")
    parser.add_argument("--patience", type=int, default=5, help="BC early-stopping patience (epochs)")
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--out", type=Path, default=None, help="JSON file for the records")
    parser.add_argument("--table", type=Path, nargs="+", default=None, help="only print the tables of JSON files")
    args = parser.parse_args()
    if args.table:
        print_tables([r for path in args.table for r in json.loads(path.read_text())["records"]])
        return

    records: list[dict[str, Any]] = []

    def save() -> None:
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(
                json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "records": records}, indent=1)
            )

    if "spread" in args.task:
        baseline = random_return(3, args.eval_episodes, 100_000)
        for algo in args.algo or ["ppo", "ppo-reg"]:
            for seed in range(args.spread_seeds):
                for record in run_spread(algo, seed, args, baseline):
                    records.append(record)
                    print(json.dumps(record), flush=True)
                save()
    if "spread10" in args.task:
        records.append(run_spread10(args))
        print(json.dumps(records[-1]), flush=True)
        save()
    if "matrix" in args.task:
        for algo in args.algo or ["dqn", "ppo", "ppo-reg"]:
            for seed in range(args.seeds):
                records.append(run_matrix(algo, seed, args))
                print(json.dumps(records[-1]), flush=True)
                save()
    print_tables(records)


if __name__ == "__main__":
    main()
