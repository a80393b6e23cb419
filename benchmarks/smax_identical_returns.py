"""Why T-PPO, T-PPO + attention and distilled T-PPO score the same on SMAX 3m, episode for episode.

``suite.json`` gives the three methods the same greedy return on every seed (to 16 digits). This
script plays the suite's greedy evaluation (``smax/3m``, 20 episodes, episode ``i`` reset with
``10_000 + i``) with:

- the env alone: are the 20 starts different, and does replaying a policy replay its episodes;
- six *scripts*, one per priority order of the 3 enemies: every ally attacks the first enemy of
  the order that its action mask lets it shoot, else moves with action 1 (towards the enemy side);
- floors: uniform random valid actions (3 generator seeds) and untrained T-PPO (3 model seeds);
- the suite's trained policies, from a ``python -m benchmarks.suite`` log folder: ``tppo`` and ``tppo-attention``
  (their ``model.zip``) and ``distilled`` (re-distilled from ``tppo``'s model with the suite's
  settings, which are seeded). For each: its greedy returns (also through ``evaluate_joint``, as
  the suite calls it), the share of its decisions that the best-matching script takes as well,
  the mean probability of its greedy action, the share of real steps where the policies of a seed
  choose the same joint action on the same observations, and the sampled (torch-seeded)
  evaluation.

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" OMP_NUM_THREADS=1 \\
        python -m benchmarks.suite --tasks smax-3m --methods tppo tppo-attention distilled --seeds 0 1 2 \\
        --log-folder logs/smax_probe
    XLA_FLAGS=... OMP_NUM_THREADS=1 python -m benchmarks.smax_identical_returns --runs logs/smax_probe \\
        --out benchmarks/results/smax_identical_returns.json

Needs JaxMARL's environment (see README); run it from the repository root (it imports the suite's
package, ``benchmarks.suite``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import itertools
import json
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any, cast

import numpy as np
import torch as th

from benchmarks.suite.methods import zoo_method
from benchmarks.suite.runs import Run
from benchmarks.suite.tasks import EVAL_SEED, TASKS
from benchmarks.suite.training import build_seqmarl, distill_settings
from seqmarl import DecentralizedPolicy, distill, evaluate_joint
from seqmarl.evaluation import WinRate, play_episodes
from seqmarl.joint import JointPolicy
from seqmarl.sequential.options import SequentialOptions
from seqmarl.zoo.callbacks import EVALUATIONS_FILE
from seqmarl.zoo.experiment import make_env

TASK = "smax-3m"
N_MOVES = 5  # SMAX: 4 moves and stop, then one attack per enemy
MOVE = 1
Act = Callable[[Mapping[str, Any], Mapping[str, Any], list[str]], dict[str, Any]]


def script(order: tuple[int, ...]) -> Act:
    """Attack the first shootable enemy of ``order``; no enemy in range: move with action ``MOVE``."""

    def act(observations: Mapping[str, Any], infos: Mapping[str, Any], live: list[str]) -> dict[str, Any]:
        actions = {}
        for agent in live:
            mask = infos[agent]["action_mask"]
            targets = [e for e in order if mask[N_MOVES + e]]
            actions[agent] = N_MOVES + targets[0] if targets else MOVE
        return actions

    return act


class Recorder:
    """Wraps an ``act``: keeps every real step's observations, infos, live agents and actions."""

    def __init__(self, act: Act) -> None:
        self.inner = act
        self.steps: list[tuple[dict[str, Any], dict[str, Any], list[str], dict[str, int]]] = []

    def __call__(self, observations: Mapping[str, Any], infos: Mapping[str, Any], live: list[str]) -> dict[str, Any]:
        actions = self.inner(observations, infos, live)
        self.steps.append((dict(observations), dict(infos), list(live), {a: int(v) for a, v in actions.items()}))
        return actions


def joint_act(policy: JointPolicy, par_env: Any, deterministic: bool, greedy_probs: list[float]) -> Act:
    """The joint policy's actions as ``evaluate_joint`` plays them, noting the probability of each choice."""

    def act(observations: Mapping[str, Any], infos: Mapping[str, Any], live: list[str]) -> dict[str, Any]:
        state = [par_env.state()] if policy.encoder.includes_state else None
        rounds = policy.new_rounds([observations], [infos], state, [live])
        while (pending := rounds.pending()).size:
            obs, masks = rounds.observe(pending), rounds.action_masks(pending)
            tensor, _ = policy.model.policy.obs_to_tensor(obs)
            with th.no_grad():
                probs = policy.model.policy.get_distribution(tensor, action_masks=masks).distribution.probs.numpy()
            actions, _ = policy.model.predict(obs, deterministic=deterministic, action_masks=masks)
            greedy_probs.extend(probs.max(axis=-1).tolist())
            rounds.act(actions, pending)
        return rounds.joint_actions()[0]

    return act


def student_act(student: DecentralizedPolicy, deterministic: bool, greedy_probs: list[float]) -> Act:
    """The decentralized policy's actions as ``evaluate_decentralized`` plays them, noting each choice's probability."""

    def act(observations: Mapping[str, Any], infos: Mapping[str, Any], live: list[str]) -> dict[str, Any]:
        for agent in live:
            own, mask = student.agent_input(agent, observations[agent], infos.get(agent))
            logits = student.outputs(own[None], np.array([student.encoder.agent_index[agent]]))
            logits = logits.masked_fill(~th.as_tensor(mask[None]), float("-inf"))
            greedy_probs.append(float(th.softmax(logits, dim=-1).max()))
        return student.predict({a: observations[a] for a in live}, deterministic, infos=infos)

    return act


def play(env: Any, act: Act, episodes: int) -> dict[str, Any]:
    wins = WinRate()
    options = SequentialOptions(team_reward="mean")
    returns, lengths = play_episodes(
        env, env.possible_agents, act, options, episodes, EVAL_SEED, episode_end_callback=wins
    )
    return {
        "mean": float(np.mean(returns)),
        "win_rate": wins.rate,
        "returns": [float(r) for r in returns],
        "lengths": lengths,
    }


def script_agreement(steps: list[Any], order: tuple[int, ...]) -> float:
    """Share of the recorded agent decisions that ``script(order)`` takes on the same step."""
    scripted = script(order)
    same = total = 0
    for observations, infos, live, actions in steps:
        expected = scripted(observations, infos, live)
        same += sum(expected[a] == actions[a] for a in live)
        total += len(live)
    return same / total


def joint_agreement(steps: list[Any], act: Callable[[Any, Any, list[str]], dict[str, Any]]) -> float:
    """Share of the recorded real steps where ``act`` chooses the recorded joint action."""
    same = sum({a: int(v) for a, v in act(o, i, live).items()} == actions for o, i, live, actions in steps)
    return same / len(steps)


def distilled(root: Path, seed: int) -> DecentralizedPolicy:
    """The suite's ``distilled`` student of ``seed`` (the suite's ``distill_tppo`` settings, seeded: the same one)."""
    experiment, settings = distill_settings(TASKS[TASK], seed)
    teacher = Run(root, TASK, zoo_method(TASKS[TASK]), seed).path / "model.zip"
    return distill(JointPolicy.load(teacher, env=experiment.make_env(), device="cpu"), experiment.make_env, **settings)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=Path, required=True, help="a suite --log-folder with smax-3m runs")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/smax_identical_returns.json"))
    args = parser.parse_args()
    start = time.perf_counter()
    n = args.episodes
    env = make_env(TASKS[TASK].env_id, {}, [])
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    command = " ".join(["python", "-m", "benchmarks.smax_identical_returns", *sys.argv[1:]])
    meta = {
        "command": command,
        "commit": commit,
        "task": TASK,
        "episodes": n,
        "eval_seed": EVAL_SEED,
        "script_move_action": MOVE,
    }
    out: dict[str, Any] = {"meta": meta}

    # the env: different starts, and the same episodes for the same actions
    starts = [np.concatenate([np.ravel(o) for o in env.reset(seed=EVAL_SEED + i)[0].values()]) for i in range(n)]
    again = np.concatenate([np.ravel(o) for o in env.reset(seed=EVAL_SEED)[0].values()])
    scripts = {"".join(map(str, order)): play(env, script(order), n) for order in itertools.permutations(range(3))}
    replay = play(env, script((0, 1, 2)), n)
    out["env"] = {
        "distinct_starts": len({s.tobytes() for s in starts}),
        "same_seed_same_start": bool(np.array_equal(again, starts[0])),
        "replay_same_returns": replay["returns"] == scripts["012"]["returns"],
    }
    out["scripts"] = scripts
    k = TASKS[TASK].curve_episodes  # what a point of the suite's learning curve plays
    meta["curve_episodes"] = k
    out["scripts_curve_mean"] = {o: float(np.mean(row["returns"][:k])) for o, row in scripts.items()}

    # floors: random valid actions, untrained T-PPO
    floors: dict[str, Any] = {}
    for seed in args.seeds:
        rng = np.random.default_rng(seed)

        def random_act(o: Any, infos: Mapping[str, Any], live: list[str], rng: Any = rng) -> dict[str, Any]:
            return {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in live}

        floors[f"random_{seed}"] = play(env, random_act, n)
    with TemporaryDirectory() as tmp:
        for seed in args.seeds:
            trainer = build_seqmarl(Run(Path(tmp), TASK, "tppo", seed))
            untrained = trainer.evaluate(n, True)
            floors[f"untrained_tppo_{seed}"] = {
                "mean": untrained.mean,
                "win_rate": untrained.win_rate,
                "returns": untrained.returns,
                "lengths": untrained.lengths,
            }
            trainer.vec_env.close()
    out["floors"] = floors

    # the trained policies
    trained: dict[str, Any] = {}
    for seed in args.seeds:
        per_method: dict[str, Any] = {}
        recorded: dict[str, list[Any]] = {}
        acts: dict[str, Callable[[Any, Any, list[str]], dict[str, Any]]] = {}
        for method in ("tppo", "tppo-attention", "distilled"):
            run = Run(args.runs, TASK, method, seed)
            suite_result = json.loads((run.path / "result.json").read_text()) if run.done else {}
            probs: list[float] = []
            if method == "distilled":
                student = distilled(args.runs, seed)
                recorder = Recorder(student_act(student, True, probs))
                acts[method] = lambda o, i, live, p=student: p.predict({a: o[a] for a in live}, True, infos=i)
                greedy = play(env, recorder, n)
                th.manual_seed(EVAL_SEED)
                sampled = play(env, student_act(student, False, []), n)
                extra: dict[str, Any] = {"distill_agreement": float(student.info.agreement)}
            else:
                policy = JointPolicy.load(run.path / "model.zip", env=env, device="cpu", seed=EVAL_SEED)
                recorder = Recorder(joint_act(policy, env, True, probs))
                greedy = play(env, recorder, n)
                acts[method] = lambda o, i, live, p=policy: p.predict(o, True, infos=i, agents=live)
                fresh = JointPolicy.load(run.path / "model.zip", env=env, device="cpu", seed=EVAL_SEED)
                via_suite = cast(
                    tuple[list[float], list[int]],
                    evaluate_joint(
                        fresh, env, n_eval_episodes=n, deterministic=True, seed=EVAL_SEED, return_episode_rewards=True
                    ),
                )
                th.manual_seed(EVAL_SEED)
                sampled = play(env, joint_act(policy, env, False, []), n)
                extra = {
                    "evaluate_joint_same_returns": [float(r) for r in via_suite[0]] == greedy["returns"],
                    "parameters": int(sum(p.numel() for p in policy.model.policy.parameters())),
                }
            extra.update(mean_greedy_probability=float(np.mean(probs)), min_greedy_probability=float(np.min(probs)))
            recorded[method] = recorder.steps
            agreements = {o: script_agreement(recorder.steps, tuple(map(int, o))) for o in scripts}
            best = max(agreements, key=lambda o: agreements[o])
            curve_file = run.path / EVALUATIONS_FILE
            if curve_file.is_file() and method != "distilled":  # the suite's curve: 5-episode greedy means
                curve = np.load(curve_file)
                means = curve["results"].tolist()
                # the script whose first episodes give a point's mean (the last point: the final 20 episodes)
                matches = [next((o for o, v in out["scripts_curve_mean"].items() if v == m), None) for m in means[:-1]]
                extra["curve"] = {"real_steps": curve["real_steps"].tolist(), "mean": means, "script_of_point": matches}
            per_method[method] = {
                **greedy,
                **extra,
                "decisions": sum(len(s[2]) for s in recorder.steps),
                "best_script": best,
                "script_agreement": agreements[best],
                "script_agreements": agreements,
                "suite_train_wall_s": suite_result.get("train_wall_s"),
                "real_steps": suite_result.get("real_steps"),
                "same_returns_as_best_script": greedy["returns"] == scripts[best]["returns"],
                "suite_result_same_returns": suite_result.get("returns") == greedy["returns"] if suite_result else None,
                "sampled": {k: sampled[k] for k in ("mean", "win_rate", "returns")},
            }
        # the other methods' joint actions on the real steps each method visited
        per_method["joint_agreement"] = {
            f"{a} on {b}'s steps": joint_agreement(recorded[b], acts[a]) for a in acts for b in recorded if a != b
        }
        trained[str(seed)] = per_method
    out["trained"] = trained
    out["meta"]["wall_s"] = time.perf_counter() - start

    print(f"env: {out['env']}")
    print(f"{'policy':28} {'mean':>8} {'won':>5}  returns")
    for name, row in {**{f"script {k}": v for k, v in scripts.items()}, **floors}.items():
        print(f"{name:28} {row['mean']:8.4f} {row['win_rate']:5.2f}  {np.round(row['returns'], 3).tolist()}")
    for seed, per_method in trained.items():
        for method, row in per_method.items():
            if method == "joint_agreement":
                print(f"seed {seed} joint agreement: " + ", ".join(f"{k} {v:.3f}" for k, v in row.items()))
                continue
            print(
                f"seed {seed} {method:20} {row['mean']:8.4f} {row['win_rate']:5.2f}  best script "
                f"{row['best_script']} (agreement {row['script_agreement']:.4f}, same returns "
                f"{row['same_returns_as_best_script']}), greedy p {row['mean_greedy_probability']:.3f}, "
                f"sampled {row['sampled']['mean']:.4f}"
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out} ({out['meta']['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
